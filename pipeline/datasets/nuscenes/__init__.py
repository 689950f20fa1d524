"""The nuScenes adapter (v1.0 tables, nuScenes-lidarseg labels), without the devkit."""

from superflow.pipeline.datasets.nuscenes.io import check_image, read_image, read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.labels import (
    CLASS_NAMES_16,
    IGNORE_INDEX_16,
    NUM_CLASSES_16,
    labels16_from_raw,
    labels16_lut,
)
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader, SceneInfo, multisweep_points

__all__ = [
    "CLASS_NAMES_16",
    "IGNORE_INDEX_16",
    "NUM_CLASSES_16",
    "NuScenesReader",
    "SceneInfo",
    "check_image",
    "labels16_from_raw",
    "labels16_lut",
    "multisweep_points",
    "read_image",
    "read_lidarseg",
    "read_points",
]
