"""The SemanticKITTI adapter (velodyne scans, semantic labels, calib/poses/times), without the devkit."""

from superflow.pipeline.datasets.semantickitti.constants import (
    CLASS_NAMES,
    DATASET_NAME,
    IGNORE_INDEX,
    LEARNING_MAP,
    LEARNING_MAP_INV,
    NUM_CLASSES,
    RAW_LABEL_NAMES,
    SPLITS,
)
from superflow.pipeline.datasets.semantickitti.io import (
    learning_labels,
    learning_lut,
    read_calibration,
    read_poses,
    read_raw_labels,
    read_scan,
    read_times,
)
from superflow.pipeline.datasets.semantickitti.reader import KittiScan, SemanticKittiReader, lidar_poses, scan_token

__all__ = [
    "CLASS_NAMES",
    "DATASET_NAME",
    "IGNORE_INDEX",
    "LEARNING_MAP",
    "LEARNING_MAP_INV",
    "NUM_CLASSES",
    "RAW_LABEL_NAMES",
    "SPLITS",
    "KittiScan",
    "SemanticKittiReader",
    "learning_labels",
    "learning_lut",
    "lidar_poses",
    "read_calibration",
    "read_poses",
    "read_raw_labels",
    "read_scan",
    "read_times",
    "scan_token",
]
