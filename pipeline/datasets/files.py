"""What an adapter's `input_stamp` records of a data file: its size and mtime_ns (one stat, no read)."""

from __future__ import annotations

import os
from pathlib import Path


def file_stat(path: Path, dataroot: Path) -> tuple[str, int | None, int | None]:
    """(path relative to `dataroot`, size, mtime_ns), or (path, None, None) when it cannot be stat'ed."""
    name = os.path.relpath(path, dataroot)
    try:
        st = os.stat(path)
    except OSError:
        return name, None, None
    return name, int(st.st_size), int(st.st_mtime_ns)
