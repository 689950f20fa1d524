"""Loaders for the SemanticKITTI files: velodyne `.bin`, `.label`, `calib.txt`, `poses.txt`, `times.txt`.

The `.label`, calib, poses and times formats are those every KITTI-layout dataset shares; their
readers live in `superflow.pipeline.datasets.kitti_layout.io` and are re-exported here. Formats:
FORMATS.md section 1 (semantic-kitti-api `auxiliary/laserscan.py`, `generate_sequential.py`):
- `.bin`: headerless little-endian float32 rows [x, y, z, remission], N = bytes / 16.
- `.label`: one little-endian uint32 per point; semantic id = l & 0xFFFF, instance id = l >> 16.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superflow.pipeline.datasets.files import read_float_records
from superflow.pipeline.datasets.kitti_layout.io import (
    LABEL_BYTES,
    SEMANTIC_MASK,
    read_calibration,
    read_poses,
    read_raw_labels,
    read_times,
)

__all__ = ["LABEL_BYTES", "POINT_DIMS", "SEMANTIC_MASK", "read_calibration", "read_poses", "read_raw_labels",
           "read_scan", "read_times"]

POINT_DIMS = 4  # x, y, z, remission


def read_scan(path: Path | str) -> np.ndarray:
    """Read one velodyne scan (`sequences/NN/velodyne/XXXXXX.bin`): (N, 4) float32 [x, y, z, remission],
    metres in the velodyne frame (x forward, y left, z up), ego-motion compensated; remission as stored
    (0..1 in SemanticKITTI).

    Raises:
        DataFileError: the file is missing, empty, not a multiple of 16 bytes, or holds NaN/inf
            (`superflow.pipeline.datasets.files.read_float_records`).
    """
    return read_float_records(path, POINT_DIMS, what="velodyne scan")
