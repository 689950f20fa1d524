"""What every adapter reads the same way: a fingerprint's view of a file (its size and mtime_ns: one
stat, no read) and headerless binary point files of float32 records."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError

FLOAT32_BYTES = np.dtype(np.float32).itemsize


def file_stat(path: Path | str, dataroot: Path | None = None) -> tuple[str, int | None, int | None]:
    """(path relative to `dataroot` (as given without one), size, mtime_ns), or (path, None, None) when
    it cannot be stat'ed."""
    name = os.path.relpath(path, dataroot) if dataroot is not None else str(path)
    try:
        st = os.stat(path)
    except OSError:
        return name, None, None
    return name, int(st.st_size), int(st.st_mtime_ns)


def read_float_records(path: Path | str, dims: int, *, what: str) -> np.ndarray:
    """Read a headerless file of little-endian float32 records of `dims` values each (a nuScenes
    `.pcd.bin`, a SemanticKITTI velodyne `.bin`).

    Args:
        path: the file.
        dims: values per record (point).
        what: what the file is, for the messages ("LiDAR file", "velodyne scan").

    Returns:
        (N, dims) float32.

    Raises:
        DataFileError: the file is missing, empty, truncated (size not a multiple of the record) or
            holds non-finite values.
    """
    path = Path(path)
    record_bytes = dims * FLOAT32_BYTES
    try:
        size = path.stat().st_size
    except OSError as e:
        raise DataFileError(f"{what} {path} cannot be read ({e}); is the dataset fully extracted?") from e
    if size == 0 or size % record_bytes != 0:
        raise DataFileError(
            f"{what} {path} has {size} bytes, not a positive multiple of {record_bytes} "
            f"({dims} float32 per point); it is empty or truncated, re-extract it"
        )
    points = np.fromfile(path, dtype="<f4").reshape(-1, dims)
    if not np.all(np.isfinite(points)):
        raise DataFileError(f"{what} {path} holds NaN or infinite values; it is corrupt, re-extract it")
    return points.astype(np.float32, copy=False)
