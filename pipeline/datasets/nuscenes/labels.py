"""nuScenes-lidarseg labels: the 32 fine categories mapped to the 16 evaluation classes.

The map goes by category NAME, through category.json's `index` field, as the devkit's
`LidarsegClassMapper` does: a release that numbered its categories differently still maps right.
The numbering (1..16, 0 = ignore) is the devkit's and SLidR's; FORMATS.md section 3 records that the
devkit, SLidR and mmdet3d agree on it.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DatasetError
from superflow.schemas.constants import CLASS_NAMES, IGNORE_LABEL, NUM_CLASSES

logger = logging.getLogger(__name__)

IGNORE_INDEX_16 = IGNORE_LABEL
NUM_CLASSES_16 = NUM_CLASSES

# Indexed by the 16-class label: CLASS_NAMES_16[label] is its name, [0] is the ignore class.
CLASS_NAMES_16: tuple[str, ...] = ("ignore", *CLASS_NAMES)

# Fine category name -> 16-class label (devkit `LidarsegClassMapper.get_fine2coarse` + `get_coarse2idx`).
LABEL16_OF_CATEGORY: Mapping[str, int] = {
    "noise": 0,
    "animal": 0,
    "human.pedestrian.adult": 7,
    "human.pedestrian.child": 7,
    "human.pedestrian.construction_worker": 7,
    "human.pedestrian.personal_mobility": 0,
    "human.pedestrian.police_officer": 7,
    "human.pedestrian.stroller": 0,
    "human.pedestrian.wheelchair": 0,
    "movable_object.barrier": 1,
    "movable_object.debris": 0,
    "movable_object.pushable_pullable": 0,
    "movable_object.trafficcone": 8,
    "static_object.bicycle_rack": 0,
    "vehicle.bicycle": 2,
    "vehicle.bus.bendy": 3,
    "vehicle.bus.rigid": 3,
    "vehicle.car": 4,
    "vehicle.construction": 5,
    "vehicle.emergency.ambulance": 0,
    "vehicle.emergency.police": 0,
    "vehicle.motorcycle": 6,
    "vehicle.trailer": 9,
    "vehicle.truck": 10,
    "flat.driveable_surface": 11,
    "flat.other": 12,
    "flat.sidewalk": 13,
    "flat.terrain": 14,
    "static.manmade": 15,
    "static.other": 0,
    "static.vegetation": 16,
    "vehicle.ego": 0,
}

# Marks raw indices that category.json does not define, so a stray value is caught, not mislabelled.
_UNDEFINED = 255


def labels16_lut(categories: Iterable[Mapping[str, Any]]) -> np.ndarray:
    """A lookup table raw lidarseg index -> 16-class label, built from category.json by name.

    Args:
        categories: the category.json records ({token, name, description, index}).

    Returns:
        (256,) uint8; entries for indices category.json does not define hold 255.

    Raises:
        DatasetError: a record has no `index` (the pre-lidarseg category.json), an index is out of
            0..254 or repeated, or a name is not a nuScenes-lidarseg category.
    """
    lut = np.full(256, _UNDEFINED, dtype=np.uint8)
    for cat in categories:
        name = cat.get("name")
        if "index" not in cat:
            raise DatasetError(
                f"category {name!r} has no 'index'; use the category.json shipped with nuScenes-lidarseg"
            )
        index = cat["index"]
        if not isinstance(index, int) or not 0 <= index < _UNDEFINED or lut[index] != _UNDEFINED:
            raise DatasetError(f"category {name!r} has index {index!r}, out of range 0..254 or used twice")
        if name not in LABEL16_OF_CATEGORY:
            raise DatasetError(
                f"category {name!r} (index {index}) is not a nuScenes-lidarseg category; "
                f"known names: {sorted(LABEL16_OF_CATEGORY)}"
            )
        lut[index] = LABEL16_OF_CATEGORY[name]
    return lut


def labels16_from_raw(raw: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """Map raw lidarseg indices to the 16 classes.

    Args:
        raw: (N,) uint8 raw indices, as `read_lidarseg` returns them.
        lut: (256,) uint8 table from `labels16_lut`.

    Returns:
        (N,) uint8 labels in 0..16, 0 = ignore.

    Raises:
        DatasetError: a raw index is not defined in category.json.
    """
    raw = np.asarray(raw)
    if raw.dtype != np.uint8:
        raise DatasetError(f"raw lidarseg labels must be uint8, got {raw.dtype}")
    out = lut[raw]
    bad = out == _UNDEFINED
    if np.any(bad):
        values = sorted(set(np.unique(raw[bad]).tolist()))
        raise DatasetError(f"raw lidarseg indices {values} are not defined in category.json; the label file is corrupt")
    return out
