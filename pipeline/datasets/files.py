"""What every adapter reads the same way: a fingerprint's view of a file (its size and mtime_ns: one
stat, no read), whole data files read safely (`read_regular`), and headerless binary point files of
float32 records.

Every data file is read through `read_regular`: it is opened without blocking and checked with fstat
before a byte is read, so a FIFO (which would block the worker forever), a device such as /dev/zero
(which reads without end), a socket or a folder in a file's place is one DataFileError for that sample,
and a regular file larger than its format can hold is refused before it fills memory. The caps:

    LiDAR point file      MAX_POINTS records (2^24: ~50x a 128-beam sensor's sweep)   `point_file_cap`
    label files           exactly one value per point of their scan                   (the reader's own)
    images (any format    4 bytes per channel of a W x H x 3 image plus 1 MiB of      `image_file_cap`
    cv2 decodes)          metadata: a 16-bit RGBA PNG stores 8 per pixel, a JPEG at
                          its worst under 4 per channel
    small text files      TEXT_FILE_CAP (64 MiB: a calibration, a poses or times list)
    scan `.npy` files     MAX_POINTS rows of 8 8-byte values (labels: 8 bytes per      `scan_folders.read_npy`
                          point), after a header of at most 64 KiB
    SemanticPOSS `.tag`   MAX_POINTS cells of one byte                                 `semanticposs.read_tag`
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError

FLOAT32_BYTES = np.dtype(np.float32).itemsize
MAX_POINTS = 1 << 24  # points per LiDAR file
MAX_IMAGE_SIDE = 8192  # pixels, when the table does not give an image's size
IMAGE_METADATA_BYTES = 1 << 20
TEXT_FILE_CAP = 64 << 20
_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))


def point_file_cap(dims: int) -> int:
    """The largest LiDAR file of `dims` float32 values per point that is read."""
    return MAX_POINTS * dims * FLOAT32_BYTES


def image_file_cap(width: int | None = None, height: int | None = None) -> int:
    """The largest image file of a W x H picture that is read (MAX_IMAGE_SIDE where unknown)."""
    return 4 * 3 * (width or MAX_IMAGE_SIDE) * (height or MAX_IMAGE_SIDE) + IMAGE_METADATA_BYTES


def read_regular(path: Path | str, *, max_bytes: int, what: str, cap_reason: str = "") -> np.ndarray:
    """Every byte of the regular file `path`, as a writable (size,) uint8 array.

    Args:
        path: the file (a symbolic link to a regular file is followed).
        max_bytes: the most its format can hold; a larger file is refused unread.
        what: what the file is, for the messages ("image", "LiDAR file").
        cap_reason: why `max_bytes` is the most, for the message ("one label per point of its scan").

    Raises:
        DataFileError: the file is missing or unreadable, is not a regular file (a FIFO, a device, a
            socket, a folder), is larger than `max_bytes`, or shrank while it was read.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as e:
        raise DataFileError(f"{what} {path} cannot be read ({e.strerror or e}); is the dataset fully extracted?") from None
    try:
        info = os.fstat(fd)
        kind = next((name for test, name in _KINDS if test(info.st_mode)), None)
        if kind is not None or not stat.S_ISREG(info.st_mode):
            raise DataFileError(f"{what} {path} is {kind or 'not a regular file'}, not a regular file: it cannot be "
                                "the dataset's file; put the real file there (re-extract it)")
        if info.st_size > max_bytes:
            raise DataFileError(f"{what} {path} is {info.st_size} bytes, more than it can hold ({max_bytes} bytes"
                                f"{': ' + cap_reason if cap_reason else ''}); it is not the dataset's file, re-extract it")
        return _read_all(fd, info.st_size, path, what)
    finally:
        os.close(fd)


def _read_all(fd: int, size: int, path: Path | str, what: str) -> np.ndarray:
    data = np.empty(size, dtype=np.uint8)
    view, done = memoryview(data), 0
    while done < size:
        try:
            got = os.readv(fd, [view[done:]])
        except OSError as e:
            raise DataFileError(f"{what} {path} cannot be read ({e.strerror or e}); is the disk healthy?") from None
        if got == 0:
            raise DataFileError(f"{what} {path} shrank from {size} to {done} bytes while it was read; re-extract it")
        done += got
    return data


def read_text_file(path: Path | str, *, what: str, max_bytes: int = TEXT_FILE_CAP) -> str:
    """A small UTF-8 text file read through `read_regular` (DataFileError as it raises, or for bad UTF-8)."""
    try:
        return read_regular(path, max_bytes=max_bytes, what=what).tobytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise DataFileError(f"{what} {path} is not UTF-8 text ({e}); re-extract it") from None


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
        DataFileError: the file is missing, not a regular file, larger than MAX_POINTS records, empty,
            truncated (size not a multiple of the record) or holds non-finite values.
    """
    path = Path(path)
    record_bytes = dims * FLOAT32_BYTES
    data = read_regular(path, max_bytes=point_file_cap(dims), what=what)
    size = data.shape[0]
    if size == 0 or size % record_bytes != 0:
        raise DataFileError(
            f"{what} {path} has {size} bytes, not a positive multiple of {record_bytes} "
            f"({dims} float32 per point); it is empty or truncated, re-extract it"
        )
    points = data.view("<f4").reshape(-1, dims)
    if not np.all(np.isfinite(points)):
        raise DataFileError(f"{what} {path} holds NaN or infinite values; it is corrupt, re-extract it")
    return points.astype(np.float32, copy=False)
