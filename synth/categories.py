"""The 32 nuScenes-lidarseg categories (raw index = list position) and their 16-class mapping.

Names, raw indices and the 16-class numbering follow FORMATS.md section 3 (the devkit's
`LidarsegClassMapper`, SLidR and mmdet3d agree). Raw 0 ("noise") also marks pixels and rays that hit
nothing (sky) in the synthetic ground truth, which the 16-class scheme ignores anyway.
"""

from __future__ import annotations

import numpy as np

from superflow.pipeline.datasets.nuscenes.labels import LABEL16_OF_CATEGORY

CATEGORY_NAMES: tuple[str, ...] = (
    "noise",
    "animal",
    "human.pedestrian.adult",
    "human.pedestrian.child",
    "human.pedestrian.construction_worker",
    "human.pedestrian.personal_mobility",
    "human.pedestrian.police_officer",
    "human.pedestrian.stroller",
    "human.pedestrian.wheelchair",
    "movable_object.barrier",
    "movable_object.debris",
    "movable_object.pushable_pullable",
    "movable_object.trafficcone",
    "static_object.bicycle_rack",
    "vehicle.bicycle",
    "vehicle.bus.bendy",
    "vehicle.bus.rigid",
    "vehicle.car",
    "vehicle.construction",
    "vehicle.emergency.ambulance",
    "vehicle.emergency.police",
    "vehicle.motorcycle",
    "vehicle.trailer",
    "vehicle.truck",
    "flat.driveable_surface",
    "flat.other",
    "flat.sidewalk",
    "flat.terrain",
    "static.manmade",
    "static.other",
    "static.vegetation",
    "vehicle.ego",
)

RAW_INDEX: dict[str, int] = {name: index for index, name in enumerate(CATEGORY_NAMES)}

# Raw index -> 16-class index (0 = ignore), by name through the adapter's table (FORMATS.md section 3).
RAW_TO_16: np.ndarray = np.array([LABEL16_OF_CATEGORY[name] for name in CATEGORY_NAMES], dtype=np.uint8)

# Raw classes that get sample_annotation boxes (countable "things"); the rest are stuff.
THING_PREFIXES: tuple[str, ...] = ("human.", "vehicle.", "movable_object.", "animal", "static_object.")

ATTRIBUTE_NAMES: tuple[str, ...] = (
    "vehicle.moving",
    "vehicle.stopped",
    "vehicle.parked",
    "cycle.with_rider",
    "cycle.without_rider",
    "pedestrian.sitting_lying_down",
    "pedestrian.standing",
    "pedestrian.moving",
)

# nuScenes visibility bins (token = level number as a string, as in the real table).
VISIBILITY_LEVELS: tuple[tuple[str, str, str], ...] = (
    ("1", "v0-40", "visibility of whole object is between 0 and 40%"),
    ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
    ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
    ("4", "v80-100", "visibility of whole object is between 80 and 100%"),
)


def is_thing(raw_index: int) -> bool:
    """Whether a raw class is a countable object that nuScenes annotates with boxes."""
    name = CATEGORY_NAMES[raw_index]
    return name != "vehicle.ego" and name.startswith(THING_PREFIXES)


def category_description(raw_index: int) -> str:
    """A short description for `category.json` (the real table has prose; ours says it is synthetic)."""
    return f"Synthetic SuperFlow world: {CATEGORY_NAMES[raw_index]}."
