"""A synthetic driving world written in the real nuScenes v1.0 format, with extra ground truth.

`generate_world(SynthConfig(out=...))` writes tables, LiDAR sweeps (32 beams, 20 Hz), six camera
images per keyframe, lidarseg labels and a map; `ground_truth` documents and loads the per-pixel
class/instance/depth maps and object tracks stored in `superflow_gt/` beside the dataset.
"""

from superflow.synth.config import SynthConfig, parse_image_size, tiny_config
from superflow.synth.generate import WorldSummary, generate_world
from superflow.synth.ground_truth import (
    CameraGroundTruth,
    load_camera_gt,
    load_lidar_instances,
    load_tracks,
)

__all__ = [
    "CameraGroundTruth",
    "SynthConfig",
    "WorldSummary",
    "generate_world",
    "load_camera_gt",
    "load_lidar_instances",
    "load_tracks",
    "parse_image_size",
    "tiny_config",
]
