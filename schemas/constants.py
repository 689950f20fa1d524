"""Label and camera conventions shared by the pipeline and the trainer.

The nuScenes lidarseg 16-class benchmark: stored label ids are 1..16 in the order of `CLASS_NAMES`
(id = position + 1) and 0 means "ignore" (noise, unlabelled, or classes outside the benchmark). A shard
names its own classes and cameras (attributes `class_names`, `camera_channels`); these are nuScenes'.
"""

from __future__ import annotations

from superflow.schemas.errors import ConfigError

IGNORE_LABEL = 0

CLASS_NAMES: tuple[str, ...] = (
    "barrier",
    "bicycle",
    "bus",
    "car",
    "construction_vehicle",
    "motorcycle",
    "pedestrian",
    "traffic_cone",
    "trailer",
    "truck",
    "driveable_surface",
    "other_flat",
    "sidewalk",
    "terrain",
    "manmade",
    "vegetation",
)
NUM_CLASSES = len(CLASS_NAMES)

# nuScenes' six cameras, clockwise around the vehicle starting at the front: the order the nuScenes adapter
# gives them in, so a nuScenes shard's camera index c is a position here. A shard's own cameras are its
# attribute `camera_channels` (shard v3: a Waymo shard has five); these constants name nuScenes' only.
CAMERA_CHANNELS: tuple[str, ...] = (
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_RIGHT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_FRONT_LEFT",
)
NUM_CAMERAS = len(CAMERA_CHANNELS)


def class_id(name: str) -> int:
    """The stored label id (1..16) of a class name; ConfigError listing the known names otherwise."""
    if name not in CLASS_NAMES:
        raise ConfigError(f"unknown class {name!r}; known: {list(CLASS_NAMES)}")
    return CLASS_NAMES.index(name) + 1
