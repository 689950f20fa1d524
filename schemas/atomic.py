"""Atomic publication of an artifact: write under a hidden temporary sibling, then rename.

A reader therefore sees either the previous complete artifact or the new complete one, never a partial
one. A crash leaves at most a hidden `.NAME.tmp-*` sibling, which no reader opens and which is safe to
delete (`stale_temporaries` lists them).
"""

from __future__ import annotations

import logging
import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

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
