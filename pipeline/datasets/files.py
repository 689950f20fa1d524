"""What a fingerprint records of a file (a dataset's data file, a model file): its size and mtime_ns
(one stat, no read)."""

from __future__ import annotations

import os
from pathlib import Path


def file_stat(path: Path | str, dataroot: Path | None = None) -> tuple[str, int | None, int | None]:
    """(path relative to `dataroot` (as given without one), size, mtime_ns), or (path, None, None) when
    it cannot be stat'ed."""
    name = os.path.relpath(path, dataroot) if dataroot is not None else str(path)
    try:
        st = os.stat(path)
    except OSError:
        return name, None, None
    return name, int(st.st_size), int(st.st_mtime_ns)
