"""Loaders for the nuScenes data files: LiDAR `.pcd.bin`, lidarseg `.bin`, camera JPEGs.

Every loader checks what it reads and raises `DataFileError` naming the file, so one bad file in a
dataset of a million is found by name rather than by a reshape error deep in a worker.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError, PathOutsideDatarootError
from superflow.pipeline.datasets.files import image_file_cap, read_float_records, read_regular

logger = logging.getLogger(__name__)

POINT_DIMS = 5  # x, y, z, intensity, ring


def resolve_in_dataroot(dataroot: Path, filename: str, *, table: str, token: str) -> Path:
    """The absolute path of a table row's `filename`, checked to lie inside the dataroot.

    The check is lexical (`os.path.normpath`), not `Path.resolve()`: real nuScenes installs often
    symlink `samples/` or `sweeps/` to another disk, which is legitimate, while a `..` or an absolute
    filename in a table row is not.

    Raises:
        PathOutsideDatarootError: the filename is absolute or climbs out of the dataroot.
    """
    root = os.path.normpath(os.path.abspath(dataroot))
    if not isinstance(filename, str) or not filename or os.path.isabs(filename):
        raise PathOutsideDatarootError(
            f"{table} {token}: filename {filename!r} must be a non-empty path relative to the dataroot {root}"
        )
    path = os.path.normpath(os.path.join(root, filename))
    if os.path.commonpath([root, path]) != root:
        raise PathOutsideDatarootError(
            f"{table} {token}: filename {filename!r} resolves to {path}, outside the dataroot {root}; "
            "the table row is corrupt"
        )
    return Path(path)


def read_points(path: Path | str) -> np.ndarray:
    """Read a nuScenes LiDAR file: a `.pcd.bin` of little-endian float32 records [x, y, z, intensity,
    ring], returned as (N, 5) float32 points in the sensor frame at the sweep's timestamp, metres.

    Raises:
        DataFileError: the file is missing, empty, truncated or holds non-finite values
            (`superflow.pipeline.datasets.files.read_float_records`).
    """
    return read_float_records(path, POINT_DIMS, what="LiDAR file")


def read_lidarseg(path: Path | str, n_points: int) -> np.ndarray:
    """Read a nuScenes-lidarseg label file.

    Args:
        path: `<lidar_sd_token>_lidarseg.bin`, one uint8 raw category index per point.
        n_points: the point count of the LiDAR file the labels belong to.

    Returns:
        (n_points,) uint8 raw indices (the `index` field of category.json).

    Raises:
        DataFileError: the file is missing or its length differs from n_points.
    """
    path = Path(path)
    labels = read_regular(path, max_bytes=n_points, what="lidarseg file",
                          cap_reason=f"one uint8 label per point of its {n_points}-point scan")
    if labels.shape[0] != n_points:
        raise DataFileError(
            f"lidarseg file {path} holds {labels.shape[0]} labels but its point cloud has {n_points} points; "
            "the label file belongs to another sweep or is truncated"
        )
    return labels


def _ends_with_eoi(data: np.ndarray) -> bool:
    """Whether the bytes end with a JPEG end-of-image marker, trailing zero padding aside.

    The last non-zero byte is looked for in the last 4 KiB first (a file's whole length only when
    that tail is all zeros): listing every non-zero byte of a camera JPEG cost ~1 ms."""
    tail = data[-4096:]
    nonzero = np.flatnonzero(tail)
    if nonzero.size:
        end = data.size - tail.size + int(nonzero[-1]) + 1
    else:
        nonzero = np.flatnonzero(data)
        end = int(nonzero[-1]) + 1 if nonzero.size else 0
    return end >= 2 and data[end - 2:end].tobytes() == b"\xff\xd9"


_IMREAD_RGB: int | None = getattr(cv2, "IMREAD_COLOR_RGB", None)


def _read_image_bytes(path: Path, width: int | None, height: int | None) -> np.ndarray:
    data = read_regular(path, max_bytes=image_file_cap(width, height), what="image")
    if len(data) == 0:
        raise DataFileError(f"image {path} is empty; re-extract it")
    if data[:2].tobytes() == b"\xff\xd8" and not _ends_with_eoi(data):
        # cv2 decodes a truncated JPEG without error (it fills the rest grey), so check the end marker.
        raise DataFileError(f"JPEG {path} has no end-of-image marker; it is truncated, re-extract it")
    return data


def read_image(path: Path | str, *, width: int | None = None, height: int | None = None) -> np.ndarray:
    """Decode a camera image with cv2.

    Args:
        path: a JPEG (or any format cv2 reads).
        width, height: when given, the size the image must have (from the sample_data row).

    Returns:
        (H, W, 3) uint8 image in RGB channel order.

    Raises:
        DataFileError: the file is missing, empty, truncated, undecodable or of the wrong size.
    """
    path = Path(path)
    data = _read_image_bytes(path, width, height)
    # OpenCV >= 4.10 decodes straight into RGB order (the same pixels as BGR then cvtColor, one pass
    # less); older ones (the project allows 4.9) decode BGR and convert.
    image = cv2.imdecode(data, _IMREAD_RGB if _IMREAD_RGB is not None else cv2.IMREAD_COLOR)
    if image is None:
        raise DataFileError(f"image {path} cannot be decoded; it is corrupt, re-extract it")
    h, w = image.shape[:2]
    if (width is not None and w != width) or (height is not None and h != height):
        raise DataFileError(f"image {path} is {w}x{h} but its table row says {width}x{height}")
    return image if _IMREAD_RGB is not None else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def check_image(path: Path | str, *, width: int | None = None, height: int | None = None) -> tuple[int, int]:
    """Decode an image fully and return its (width, height); raise DataFileError as `read_image` does."""
    image = read_image(path, width=width, height=height)
    return int(image.shape[1]), int(image.shape[0])
