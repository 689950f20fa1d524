"""Loaders for the SemanticKITTI files: velodyne `.bin`, `.label`, `calib.txt`, `poses.txt`, `times.txt`.

Every loader checks what it reads and raises an error naming the file (DataFileError for a data file,
CalibrationError for a calibration or pose file), so one bad scan among 43,000 is found by name.
Formats (FORMATS.md section 1, semantic-kitti-api `auxiliary/laserscan.py`, `generate_sequential.py`):
- `.bin`: headerless little-endian float32 rows [x, y, z, remission], N = bytes / 16.
- `.label`: one little-endian uint32 per point; semantic id = l & 0xFFFF, instance id = l >> 16.
- `calib.txt`: lines `KEY: 12 floats`, a row-major 3x4 matrix (P0..P3, Tr); unlike the devkit's
  `parse_calibration` we skip blank lines.
- `poses.txt`: one row-major 3x4 matrix per scan (12 floats): the cam0 pose of scan i in scan 0's cam0.
- `times.txt`: one float per scan, seconds since the sequence start.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import CalibrationError, DataFileError
from superflow.pipeline.datasets.files import read_float_records, read_regular, read_text_file

logger = logging.getLogger(__name__)

POINT_DIMS = 4  # x, y, z, remission
LABEL_BYTES = np.dtype(np.uint32).itemsize
SEMANTIC_MASK = 0xFFFF


def read_scan(path: Path | str) -> np.ndarray:
    """Read one velodyne scan (`sequences/NN/velodyne/XXXXXX.bin`): (N, 4) float32 [x, y, z, remission],
    metres in the velodyne frame (x forward, y left, z up), ego-motion compensated; remission as stored
    (0..1 in SemanticKITTI).

    Raises:
        DataFileError: the file is missing, empty, not a multiple of 16 bytes, or holds NaN/inf
            (`superflow.pipeline.datasets.files.read_float_records`).
    """
    return read_float_records(path, POINT_DIMS, what="velodyne scan")


def read_raw_labels(path: Path | str, n_points: int) -> np.ndarray:
    """Read one `.label` file as stored.

    Args:
        path: `sequences/NN/labels/XXXXXX.label` (or `scribbles/` for ScribbleKITTI).
        n_points: the point count of the scan the labels belong to.

    Returns:
        (n_points,) uint32 raw labels: semantic id in the lower 16 bits, instance id in the upper 16.

    Raises:
        DataFileError: the file is missing, not a multiple of 4 bytes, or holds another count than n_points.
    """
    path = Path(path)
    data = read_regular(path, max_bytes=LABEL_BYTES * n_points, what="label file",
                        cap_reason=f"one uint32 label per point of its {n_points}-point scan")
    if data.shape[0] % LABEL_BYTES != 0:
        raise DataFileError(f"label file {path} has {data.shape[0]} bytes, not a multiple of {LABEL_BYTES}; it is truncated")
    labels = data.view("<u4")
    if labels.shape[0] != n_points:
        raise DataFileError(
            f"label file {path} holds {labels.shape[0]} labels but its scan has {n_points} points; "
            "the label file belongs to another scan or is truncated"
        )
    return labels.astype(np.uint32, copy=False)


def _matrix_rows(path: Path, kind: str) -> list[tuple[int, str]]:
    try:
        text = read_text_file(path, what=f"{kind} file")
    except DataFileError as e:
        raise CalibrationError(str(e)) from None
    return [(number, line.strip()) for number, line in enumerate(text.splitlines(), start=1)]


def _floats(text: str, count: int, path: Path, number: int, kind: str) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as e:
        raise CalibrationError(f"{kind} file {path} line {number}: {e}; expected {count} numbers") from e
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise CalibrationError(
            f"{kind} file {path} line {number}: expected {count} finite numbers, got {len(values)}: {text[:80]!r}"
        )
    return values


def _to_4x4(row_major_3x4: np.ndarray) -> np.ndarray:
    out = np.eye(4, dtype=np.float64)
    out[:3, :4] = row_major_3x4.reshape(3, 4)
    return out


def read_calibration(path: Path | str) -> dict[str, np.ndarray]:
    """Read `calib.txt`.

    Returns:
        key -> (4, 4) float64, each 3x4 matrix padded with the row [0, 0, 0, 1] as the devkit does:
        "P0".."P3" (projection of rectified camera i) and "Tr" (cam0_from_velo).

    Raises:
        CalibrationError: the file is missing, a line is not `KEY: 12 numbers`, a key repeats, or there
            is no `Tr:` line.
    """
    path = Path(path)
    calib: dict[str, np.ndarray] = {}
    for number, line in _matrix_rows(path, "calibration"):
        if not line:
            continue  # the devkit crashes on blank lines; they carry nothing
        key, sep, rest = line.partition(":")
        key = key.strip()
        if not sep or not key:
            raise CalibrationError(f"calibration file {path} line {number} is not 'KEY: 12 numbers': {line[:80]!r}")
        if key in calib:
            raise CalibrationError(f"calibration file {path} defines {key!r} twice (line {number})")
        calib[key] = _to_4x4(_floats(rest, 12, path, number, "calibration"))
    if "Tr" not in calib:
        raise CalibrationError(
            f"calibration file {path} has no 'Tr:' line (velodyne -> cam0); found {sorted(calib)}. "
            "Use the calib.txt of the odometry benchmark's data_odometry_calib archive"
        )
    return calib


def read_poses(path: Path | str) -> np.ndarray:
    """Read `poses.txt`.

    Returns:
        (P, 4, 4) float64: line i is cam0(0)_from_cam0(i), the cam0 pose of scan i in scan 0's cam0.

    Raises:
        CalibrationError: the file is missing or a line is not 12 numbers (blank lines are allowed only
            at the end, since a blank line inside would shift every later pose onto the wrong scan).
    """
    path = Path(path)
    rows = _matrix_rows(path, "poses")
    while rows and not rows[-1][1]:
        rows.pop()
    poses = []
    for number, line in rows:
        if not line:
            raise CalibrationError(f"poses file {path} line {number} is blank; every line must hold one pose")
        poses.append(_to_4x4(_floats(line, 12, path, number, "poses")))
    return np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)


def read_times(path: Path | str) -> np.ndarray:
    """Read `times.txt`: (T,) float64 seconds since the sequence start, one line per scan.

    Raises:
        DataFileError: the file is missing or a line is not one finite number.
    """
    path = Path(path)
    lines = read_text_file(path, what="times file").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    times = np.empty(len(lines), dtype=np.float64)
    for i, line in enumerate(lines):
        try:
            times[i] = float(line)
        except ValueError as e:
            raise DataFileError(f"times file {path} line {i + 1} is not a number: {line[:40]!r}") from e
    if not np.all(np.isfinite(times)):
        raise DataFileError(f"times file {path} holds NaN or infinite times")
    return times
