"""Readers of the file formats the KITTI-layout datasets share, each checking what it reads and raising
an error naming the file (DataFileError for a data file, CalibrationError for a calibration or pose file).

Formats (FORMATS.md section 1, semantic-kitti-api `auxiliary/laserscan.py`, `generate_sequential.py`):
- `.label`: one little-endian 32-bit word per point, in the scan's point order. SemanticKITTI,
  ScribbleKITTI and SemanticPOSS put the semantic id in the lower 16 bits and the instance id in the
  upper 16 (`semantic_ids`, `instance_ids`); SemanticSTF stores the whole value as the id.
- `calib.txt`: lines `KEY: 12 floats`, a row-major 3x4 matrix (P0..P3, Tr); unlike the devkit's
  `parse_calibration` blank lines are skipped.
- `poses.txt`: one row-major 3x4 matrix per scan (12 floats): the cam0 pose of scan i in scan 0's cam0.
- `times.txt`: one float per scan, seconds since the sequence start.
Point files are headerless float32 records (`superflow.pipeline.datasets.files.read_float_records`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import CalibrationError, DataFileError
from superflow.pipeline.datasets.files import read_regular, read_text_file

LABEL_BYTES = np.dtype(np.uint32).itemsize
SEMANTIC_MASK = 0xFFFF
INSTANCE_SHIFT = 16
RIGID_TOLERANCE = 1e-4  # Tr's rotation block is a calibrated estimate, orthonormal to ~1e-6, not exactly


def read_raw_labels(path: Path | str, n_points: int) -> np.ndarray:
    """Read one `.label` file as stored.

    Args:
        path: e.g. `sequences/NN/labels/XXXXXX.label` (`scribbles/` for ScribbleKITTI).
        n_points: the point count of the scan the labels belong to.

    Returns:
        (n_points,) uint32 words (a signed int32 file reads the same bits: SemanticPOSS, SemanticSTF).

    Raises:
        DataFileError: the file is missing, not a multiple of 4 bytes, or holds another count than n_points.
    """
    path = Path(path)
    data = read_regular(path, max_bytes=LABEL_BYTES * n_points, what="label file",
                        cap_reason=f"one 32-bit label per point of its {n_points}-point scan")
    if data.shape[0] % LABEL_BYTES != 0:
        raise DataFileError(f"label file {path} has {data.shape[0]} bytes, not a multiple of {LABEL_BYTES}; it is truncated")
    labels = data.view("<u4")
    if labels.shape[0] != n_points:
        raise DataFileError(
            f"label file {path} holds {labels.shape[0]} labels but its scan has {n_points} points; "
            "the label file belongs to another scan or is truncated"
        )
    return labels.astype(np.uint32, copy=False)


def semantic_ids(words: np.ndarray) -> np.ndarray:
    """(N,) uint32 semantic ids: the lower 16 bits of `.label` words."""
    return np.asarray(words, dtype=np.uint32) & SEMANTIC_MASK


def instance_ids(words: np.ndarray) -> np.ndarray:
    """(N,) uint32 instance ids: the upper 16 bits of `.label` words."""
    return np.asarray(words, dtype=np.uint32) >> INSTANCE_SHIFT


def _matrix_rows(path: Path, kind: str) -> list[tuple[int, str]]:
    try:
        text = read_text_file(path, what=f"{kind} file")
    except DataFileError as e:
        raise CalibrationError(f"{e}; is the dataset fully extracted?") from None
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


def lidar_poses(cam0_poses: np.ndarray, cam0_from_velo: np.ndarray) -> np.ndarray:
    """LiDAR poses from cam0 poses: (P, 4, 4) float64 inv(Tr) @ P_i @ Tr for (P, 4, 4) poses and (4, 4) Tr
    (the devkit's `parse_poses`): velo(0)_from_velo(i), scan i's LiDAR frame in scan 0's."""
    velo_from_cam0 = np.linalg.inv(cam0_from_velo)  # the devkit's inverse; Tr need not be exactly rigid
    return velo_from_cam0[None] @ cam0_poses @ cam0_from_velo[None]


def check_rigid(transform: np.ndarray, where: Path) -> None:
    """CalibrationError naming `where` unless the (4, 4) transform's rotation block is a rotation."""
    rotation = transform[:3, :3]
    error = float(np.abs(rotation @ rotation.T - np.eye(3)).max())
    if error > RIGID_TOLERANCE or np.linalg.det(rotation) <= 0.0:
        raise CalibrationError(
            f"calibration file {where}: Tr's rotation block is not a rotation (|R R^T - I| = {error:.2e}, "
            f"tolerance {RIGID_TOLERANCE}); the file is corrupt"
        )
