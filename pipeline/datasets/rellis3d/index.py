"""RELLIS-3D's index files: the split lists `pt_{train,val,test}.lst` and each sequence's poses.

Split list (the official loaders, DATASETS.md section 4): one scan a line, `<scan path> [<label path>]`
relative to the dataroot, e.g. `00000/os1_cloud_node_kitti_bin/000104.bin
00000/os1_cloud_node_semantickitti_label_id/000104.label`.

Poses (the official KPConv loader, `benchmarks/KPConv-PyTorch-master/datasets/Rellis.py`): `poses.txt`
holds one row-major 3x4 matrix a line, KITTI-style, and `calib.txt` a `Tr:` line; the LiDAR pose of scan
n is inv(Tr) @ P_n @ Tr, P_n being line n + 1 (scan numbers count lines, as in SemanticKITTI).
Whether every release's calib.txt holds Tr is UNVERIFIED: the loader indexes `Tr`, so a calib.txt
without it is refused; a sequence without calib.txt takes Tr = identity (poses.txt as LiDAR poses), logged.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import CalibrationError, DataFileError, MissingTableError
from superflow.pipeline.datasets.files import read_text_file
from superflow.pipeline.datasets.semantickitti.io import read_calibration, read_poses
from superflow.pipeline.datasets.semantickitti.reader import lidar_poses

logger = logging.getLogger(__name__)

POINTS_DIR = "os1_cloud_node_kitti_bin"
LABELS_DIR = "os1_cloud_node_semantickitti_label_id"
# dataset.split -> its list file (the names of the SalsaNext benchmark's `split`).
SPLIT_FILES = {"train": "pt_train.lst", "valid": "pt_val.lst", "test": "pt_test.lst"}

_SCAN_PATH = re.compile(rf"^(\d{{5}})/{POINTS_DIR}/(\d{{6}})\.bin$")
_LABEL_PATH = re.compile(rf"^(\d{{5}})/{LABELS_DIR}/(\d{{6}})\.label$")


def read_split_list(path: Path) -> list[tuple[str, int]]:
    """(sequence, scan number) of every line of a split list, in file order.

    Raises:
        MissingTableError: the file is missing, or a line is not `<scan path> [<label path>]` of one scan.
    """
    try:
        text = read_text_file(path, what="split list")  # a FIFO or a device there is refused, never read
    except DataFileError as e:
        what = str(e).split("; ")[0]  # what is wrong, without read_regular's generic advice
        raise MissingTableError(f"{what}; download RELLIS-3D's 'Ouster LiDAR Split File' into the dataroot, or "
                                "leave dataset.split empty") from None
    scans: list[tuple[str, int]] = []
    seen: dict[tuple[str, int], int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        scan = _SCAN_PATH.match(fields[0])
        label = _LABEL_PATH.match(fields[1]) if len(fields) == 2 else None
        if scan is None or len(fields) > 2 or (len(fields) == 2 and (label is None or label.groups() != scan.groups())):
            raise MissingTableError(f"split list {path} line {number} is not 'NNNNN/{POINTS_DIR}/NNNNNN.bin "
                                    f"[NNNNN/{LABELS_DIR}/NNNNNN.label]' of one scan: {line[:120]!r}")
        key = (scan.group(1), int(scan.group(2)))
        if key in seen:
            raise MissingTableError(f"split list {path} lists {fields[0]} twice (lines {seen[key]} and {number})")
        seen[key] = number
        scans.append(key)
    return scans


def sequence_poses(folder: Path) -> np.ndarray:
    """(P, 4, 4) float64 LiDAR poses velo(0)_from_velo(n) of a sequence folder, from poses.txt and calib.txt.

    Raises:
        CalibrationError: poses.txt is missing or malformed, or calib.txt exists without a usable Tr.
    """
    cam_poses = read_poses(folder / "poses.txt")
    calib = folder / "calib.txt"
    if calib.exists():
        try:
            cam_from_velo = read_calibration(calib)["Tr"]
        except CalibrationError as e:
            raise CalibrationError(f"RELLIS-3D reads calib.txt's Tr as its official loader does: {e}") from e
    else:
        logger.warning("%s is missing: reading %s as LiDAR poses (Tr = identity)", calib, folder / "poses.txt")
        cam_from_velo = np.eye(4)
    return lidar_poses(cam_poses, cam_from_velo)


def pose_of(poses: np.ndarray, number: int, folder: Path) -> np.ndarray:
    """Scan `number`'s pose (line number + 1 of poses.txt); CalibrationError when the file is too short."""
    if number >= len(poses):
        raise CalibrationError(f"poses file {folder / 'poses.txt'} has {len(poses)} poses but scan {number:06d} "
                               f"needs line {number + 1}; use the poses.txt that belongs to this sequence")
    return poses[number]
