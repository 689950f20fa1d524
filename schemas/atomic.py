"""Atomic publication of an artifact: write under a hidden temporary sibling, then rename.

The one writer of the project's artifacts (shards, tables, configs, the engine's stored outputs and
sidecars, exported models, the synthetic world's files): a reader sees either the previous complete
artifact or the new complete one, never a partial one.

- **One temporary name**: `.NAME.tmp-<12 hex>` beside `NAME` (a directory being replaced is first moved
  aside as `.NAME.tmp-<12 hex>-old`). No reader opens a hidden name, and `stale_temporaries` lists what
  interrupted writes left, which is safe to delete while no writer runs.
- **One fsync policy: none.** The rename guards against a writer killed at any moment (the page cache
  survives it); it does not guard against power loss, and a sync per artifact would dominate the many
  small writes of a run on network disks.

`atomic_path` yields the temporary path (for writers that take a path: zarr, onnx); `atomic_write`
yields an open binary file; `atomic_write_bytes` writes bytes.
"""

from __future__ import annotations

import logging
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

logger = logging.getLogger(__name__)

_TMP_MARK = ".tmp-"


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def atomic_path(final: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary sibling path to write a file or directory at; publish it as `final` on success.

    On an exception the temporary is removed and `final` is left untouched. An existing `final` is
    replaced. A directory cannot be renamed over a non-empty directory on POSIX, so an old directory is
    first moved aside under another hidden name and removed after the new one is in place.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex[:12]
    tmp = final.with_name(f".{final.name}{_TMP_MARK}{token}")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp}: the writer produced nothing to publish as {final}")
        if final.is_dir() and not final.is_symlink():
            old = final.with_name(f".{final.name}{_TMP_MARK}{token}-old")
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old)
        else:
            os.replace(tmp, final)
    except BaseException:
        # BaseException too: a KeyboardInterrupt must not leave a half-written temporary behind.
        _remove(tmp)
        raise
    logger.debug("published %s", final)


def stale_temporaries(directory: str | os.PathLike[str]) -> list[Path]:
    """Temporaries that interrupted writes left in `directory` (safe to delete when no writer runs)."""
    return sorted(p for p in Path(directory).iterdir() if p.name.startswith(".") and _TMP_MARK in p.name)


def atomic_write(final: str | os.PathLike[str], write: Callable[[IO[bytes]], object]) -> Path:
    """Call `write` on a binary file opened at a temporary sibling of `final`, then publish it as `final`."""
    with atomic_path(final) as tmp:
        with open(tmp, "wb") as handle:
            write(handle)
    return Path(final)


def atomic_write_bytes(final: str | os.PathLike[str], data: bytes) -> Path:
    """Write `data` to `final` atomically."""
    return atomic_write(final, lambda handle: handle.write(data))
