"""The facts of `config/semantic-kitti.yaml` (semantic-kitti-api), typed out: raw label names, the
learning map onto the 19 evaluation classes, their names and the official split.

Copied by hand from /work/shared/data/semantic-kitti.yaml (FORMATS.md section 1), so the adapter needs
no YAML file at run time; a test compares these constants with that file when it is present.
"""

from __future__ import annotations

from collections.abc import Mapping

DATASET_NAME = "semantickitti"
IGNORE_INDEX = 0
NUM_CLASSES = 19

# Raw SemanticKITTI semantic ids (the lower 16 bits of a .label entry) and their names (`labels`).
RAW_LABEL_NAMES: Mapping[int, str] = {
    0: "unlabeled",
    1: "outlier",
    10: "car",
    11: "bicycle",
    13: "bus",
    15: "motorcycle",
    16: "on-rails",
    18: "truck",
    20: "other-vehicle",
    30: "person",
    31: "bicyclist",
    32: "motorcyclist",
    40: "road",
    44: "parking",
    48: "sidewalk",
    49: "other-ground",
    50: "building",
    51: "fence",
    52: "other-structure",
    60: "lane-marking",
    70: "vegetation",
    71: "trunk",
    72: "terrain",
    80: "pole",
    81: "traffic-sign",
    99: "other-object",
    252: "moving-car",
    253: "moving-bicyclist",
    254: "moving-person",
    255: "moving-motorcyclist",
    256: "moving-on-rails",
    257: "moving-bus",
    258: "moving-truck",
    259: "moving-other-vehicle",
}

# Raw id -> learning class (`learning_map`): moving objects fold into their static class, and
# indistinguishable or inconsistent classes (outlier, other-structure, other-object) into 0 = ignore.
LEARNING_MAP: Mapping[int, int] = {
    0: 0,
    1: 0,
    10: 1,
    11: 2,
    13: 5,
    15: 3,
    16: 5,
    18: 4,
    20: 5,
    30: 6,
    31: 7,
    32: 8,
    40: 9,
    44: 10,
    48: 11,
    49: 12,
    50: 13,
    51: 14,
    52: 0,
    60: 9,
    70: 15,
    71: 16,
    72: 17,
    80: 18,
    81: 19,
    99: 0,
    252: 1,
    253: 7,
    254: 6,
    255: 8,
    256: 5,
    257: 5,
    258: 4,
    259: 5,
}

# Learning class -> the raw id it is written back as (`learning_map_inv`), e.g. for prediction files.
LEARNING_MAP_INV: Mapping[int, int] = {
    0: 0,
    1: 10,
    2: 11,
    3: 15,
    4: 18,
    5: 20,
    6: 30,
    7: 31,
    8: 32,
    9: 40,
    10: 44,
    11: 48,
    12: 49,
    13: 50,
    14: 51,
    15: 70,
    16: 71,
    17: 72,
    18: 80,
    19: 81,
}

# Name of learning class i+1 (class 0 is ignore), the raw names of `learning_map_inv`.
CLASS_NAMES: tuple[str, ...] = (
    "car",
    "bicycle",
    "motorcycle",
    "truck",
    "other-vehicle",
    "person",
    "bicyclist",
    "motorcyclist",
    "road",
    "parking",
    "sidewalk",
    "other-ground",
    "building",
    "fence",
    "vegetation",
    "trunk",
    "terrain",
    "pole",
    "traffic-sign",
)

# The official split (`split`), as two-digit sequence names. SLidR's loader drops 21 from test; we do not.
SPLITS: Mapping[str, tuple[str, ...]] = {
    "train": ("00", "01", "02", "03", "04", "05", "06", "07", "09", "10"),
    "valid": ("08",),
    "test": tuple(f"{i:02d}" for i in range(11, 22)),
}

# Sequences that ship semantic labels (`labels/` exists only for 00-10).
LABELLED_SEQUENCES: tuple[str, ...] = tuple(f"{i:02d}" for i in range(11))
