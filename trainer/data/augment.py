"""Per-frame augmentation: one random linear transform applied to a frame's sparse and dense cloud.

Pure functions. The transform moves points but never drops or reorders them, so the point-superpoint
pairing (and the point-pixel pairing the pipeline computed before augmentation) stays valid.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from superflow.trainer.data.arrays import CloudArrays, FrameArrays
from superflow.trainer.data.config import AugmentConfig


def sample_aug_from_lidar(config: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """A random (4, 4) float64 transform aug <- LiDAR: flip, then rotate about z, then scale.

    Every random draw is made whether or not its step is on, so switching one step off leaves the
    others' values unchanged for the same generator state.
    """
    flip_x = rng.random() < config.flip_p
    flip_y = rng.random() < config.flip_p
    angle = rng.uniform(-np.pi, np.pi)
    factor = rng.uniform(*config.scale_range)
    flip = np.diag([
        -1.0 if (config.flip_x and flip_x) else 1.0,
        -1.0 if (config.flip_y and flip_y) else 1.0,
        1.0,
    ])
    rotation = np.eye(3)
    if config.rotate_z:
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    scale = factor if config.scale else 1.0
    aug_from_lidar = np.eye(4)
    aug_from_lidar[:3, :3] = scale * rotation @ flip
    return aug_from_lidar


def transform_points(target_from_source: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """(n, 3) float32 points mapped by a (4, 4) transform: target = T @ [x, y, z, 1]."""
    # float32 on purpose: an (n, 3) @ (3, 3) product in float64 runs ~50x slower here, and float32
    # rounding (~1e-5 m at 100 m) is far below the 5-10 cm voxels the backbone sees.
    linear = np.ascontiguousarray(target_from_source[:3, :3].T, dtype=np.float32)
    out = np.dot(np.asarray(xyz, dtype=np.float32), linear)
    shift = target_from_source[:3, 3]
    if np.any(shift):
        out += shift.astype(np.float32)
    return out


def augment_frame(frame: FrameArrays, aug_from_lidar: np.ndarray) -> FrameArrays:
    """A copy of `frame` with both clouds mapped by `aug_from_lidar` (the input is left untouched)."""

    def move(cloud: CloudArrays) -> CloudArrays:
        return replace(cloud, xyz=transform_points(aug_from_lidar, cloud.xyz))

    return replace(
        frame,
        sparse=move(frame.sparse),
        dense=None if frame.dense is None else move(frame.dense),
        aug_from_lidar=aug_from_lidar @ frame.aug_from_lidar,
    )
