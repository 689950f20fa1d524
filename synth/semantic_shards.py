"""Synthetic output folders with *semantic* superpixels, for smoke runs, tests and the step benchmark.

`superflow.synth.random_shards.write_synthetic_output` writes class-agnostic (SLIC) shards with random values,
which the temporal objectives must refuse. This writer makes folders every objective can train on,
packed with `pack_group` and written by `shard_folder.write_output_folder` (so they pass the same
validation as the pipeline's):

* one scene per shard, keyframes 0.5 s apart, ``prev``/``next`` neighbours inside the shard;
* a LiDAR-like keyframe cloud: 32 beams hitting a ground plane (the last class) or a wall 15-40 m away
  whose class is the azimuth sector; reflectance depends on the class, so the class is learnable
  from the points alone, whatever the rotation augmentation;
* K semantic superpixels per sample shared by all cameras (``camera = -1``, ``class_id = k``), so the
  sample-local id k names the same class at every time step; a class seen by the cameras but by no
  point, and a class missing from a sample, exercise the validity masks;
* pooled teacher features: a fixed random prototype per class plus noise (float16);
* a dense cloud: the keyframe plus ``sweeps`` fresh scans taken 0.05 s apart from a car driving at 8 m/s.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from superflow.schemas.constants import CAMERA_CHANNELS, CLASS_NAMES, NUM_CAMERAS
from superflow.schemas.errors import ConfigError
from superflow.schemas.packing import pack_group
from superflow.schemas.shards import SHARD
from superflow.synth.shard_folder import SyntheticShard, write_output_folder

BACKEND = "synthetic-semantic"
TEACHER = "demo-random-init"
_IMAGE_WH = (1600, 900)
_KEYFRAME_DT_US = 500_000
_SWEEP_LAG_S = 0.05
_EGO_SPEED_MPS = 8.0  # a typical urban speed in nuScenes


def write_semantic_output(
    root: str | os.PathLike[str],
    *,
    seed: int = 0,
    shards: int = 2,
    samples_per_shard: int = 6,
    points_per_sample: int = 300,
    sweeps: int = 2,
    num_classes: int = 8,
    feature_dim: int = 16,
) -> Path:
    """Write a consistent output folder (shards, frames.parquet, manifest.parquet) under ``root``.

    Args:
        root: the output folder (created).
        seed: everything is drawn from ``numpy.random.default_rng(seed)``.
        shards, samples_per_shard: one scene per shard.
        points_per_sample: keyframe points per sample (nuScenes: about 34,000).
        sweeps: previous sweeps in the dense cloud.
        num_classes: K superpixels per sample (at least 3).
        feature_dim: E.
    Returns:
        ``root`` as a Path.
    """
    if num_classes < 3 or num_classes > 255 or points_per_sample < 1 or samples_per_shard < 1:
        raise ConfigError("need 3 <= num_classes <= 255, points_per_sample >= 1 and samples_per_shard >= 1")
    rng = np.random.default_rng(seed)
    prototypes = rng.standard_normal((num_classes, feature_dim)).astype(np.float32)
    scenes = [_scene(rng, prototypes, index, samples_per_shard, points_per_sample, sweeps, seed)
              for index in range(shards)]
    write_output_folder(root, scenes)
    return Path(root)


def _scene(rng: np.random.Generator, prototypes: np.ndarray, index: int, samples: int, points: int, sweeps: int,
           seed: int) -> SyntheticShard:
    """Shard ``index``: one scene of ``samples`` keyframes 0.5 s and 2.5 m apart."""
    start_us = 1_600_000_000_000_000 + index * 3_600_000_000
    per_sample = [_sample(rng, prototypes, points, sweeps, position=2.5 * i, timestamp_us=start_us + _KEYFRAME_DT_US * i)
                  for i in range(samples)]
    attrs = {
        "dataset": "synthetic-semantic",
        "sample_tokens": [f"synth-{index:04d}-{i:03d}" for i in range(samples)],
        "camera_channels": list(CAMERA_CHANNELS),
        "class_names": list(CLASS_NAMES),
        "num_sweeps": sweeps,
        "superpixel_backend": BACKEND,
        "teacher": TEACHER,
        "feature_dim": prototypes.shape[1],
        "config_fingerprint": f"synthetic-{seed}",
    }
    return SyntheticShard(pack_group(SHARD, per_sample), attrs, f"synthetic-scene-{index:04d}",
                          [f"scene-{index:04d}"] * samples)


def _keyframe(rng: np.random.Generator, n: int, num_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) float32 points and (n,) int64 class: ground (class K-1) or a wall whose class is its sector."""
    azimuth = rng.uniform(-np.pi, np.pi, n)
    elevation = np.deg2rad(rng.integers(0, 32, n) * (40.0 / 31.0) - 30.0)
    sectors = num_classes - 1
    sector = np.floor((azimuth + np.pi) / (2 * np.pi) * sectors).astype(np.int64) % sectors
    wall = 15.0 + 25.0 * (sector + 0.5) / sectors
    ground = np.where(elevation < -1e-3, 1.8 / np.tan(np.maximum(-elevation, 1e-3)), np.inf)
    hits_ground = ground < wall
    distance = np.where(hits_ground, ground, wall) + rng.normal(0.0, 0.02, n)
    xyz = np.stack(
        [
            distance * np.cos(azimuth),
            distance * np.sin(azimuth),
            np.where(hits_ground, -1.8, distance * np.tan(elevation)),
        ],
        axis=1,
    )
    label = np.where(hits_ground, num_classes - 1, sector)
    return xyz.astype(np.float32), label


def _sample(
    rng: np.random.Generator, prototypes: np.ndarray, n: int, sweeps: int, *, position: float, timestamp_us: int
) -> dict[str, np.ndarray]:
    """One sample's SHARD arrays ("subgroup/name" -> its rows or its calib entry), for `pack_group`."""
    num_classes, feature_dim = prototypes.shape
    xyz, cls = _keyframe(rng, n, num_classes)
    absent = int(rng.integers(0, num_classes - 1))  # no point and no pixel for this class
    unseen = (absent + 1) % (num_classes - 1)  # pixels but no point: a class the LiDAR misses
    seen = (rng.random(n) < 0.85) & (cls != absent) & (cls != unseen)
    superpoint = np.where(seen, cls, -1).astype(np.int32)
    intensity = np.clip(20.0 + 200.0 * cls / num_classes + rng.normal(0, 8.0, n), 0, 255).astype(np.float32)
    point_count = np.bincount(superpoint[superpoint >= 0], minlength=num_classes).astype(np.int32)
    pixel_count = rng.integers(200, 20_000, num_classes).astype(np.int32)
    pixel_count[absent] = 0
    noise = 0.3 * rng.standard_normal((num_classes, feature_dim)).astype(np.float32)
    pooled = np.where(pixel_count[:, None] > 0, prototypes + noise, 0.0).astype(np.float16)
    dense_parts = [(xyz, intensity, np.zeros(n, np.float32), superpoint)]
    for j in range(1, sweeps + 1):
        # A fresh scan (other beams and azimuths) taken from where the ego was j sweeps earlier, so the
        # ground rings land elsewhere, as in a motion-compensated sweep of a moving car.
        sweep_xyz, sweep_cls = _keyframe(rng, n, num_classes)
        sweep_xyz[:, 0] -= _EGO_SPEED_MPS * _SWEEP_LAG_S * j
        sweep_seen = (rng.random(n) < 0.85) & (sweep_cls != absent) & (sweep_cls != unseen)
        sweep_intensity = np.clip(20.0 + 200.0 * sweep_cls / num_classes + rng.normal(0, 8.0, n), 0, 255)
        dense_parts.append((sweep_xyz, sweep_intensity.astype(np.float32), np.full(n, _SWEEP_LAG_S * j, np.float32),
                            np.where(sweep_seen, sweep_cls, -1).astype(np.int32)))
    point_index = np.flatnonzero(superpoint >= 0).astype(np.int32)
    global_from_lidar = np.eye(4)
    global_from_lidar[0, 3] = position
    return {
        "points/xyz": xyz,
        "points/intensity": intensity,
        "points/ring": rng.integers(0, 32, n).astype(np.uint8),
        "points/label": (1 + cls % 16).astype(np.uint8),
        "points/superpoint": superpoint,
        "dense/xyz": np.concatenate([p[0] for p in dense_parts]),
        "dense/intensity": np.concatenate([p[1] for p in dense_parts]),
        "dense/time_lag_s": np.concatenate([p[2] for p in dense_parts]),
        "dense/superpoint": np.concatenate([p[3] for p in dense_parts]),
        "pairs/point_index": point_index,
        "pairs/camera": rng.integers(0, 6, point_index.size).astype(np.uint8),
        "pairs/uv": (rng.random((point_index.size, 2)) * (np.array(_IMAGE_WH) - 1)).astype(np.float32),
        "superpixels/camera": np.full(num_classes, -1, np.int16),
        "superpixels/class_id": np.arange(num_classes, dtype=np.int16),
        "superpixels/pixel_count": pixel_count,
        "superpixels/point_count": point_count,
        "features/pooled": pooled,
        **_calib(global_from_lidar, timestamp_us),
    }


def _calib(global_from_lidar: np.ndarray, timestamp_us: int) -> dict[str, np.ndarray]:
    """One sample's calib/ entries: identity camera extrinsics, a nuScenes-like pinhole, the given pose."""
    intrinsics = np.array([[1260.0, 0.0, 800.0], [0.0, 1260.0, 450.0], [0.0, 0.0, 1.0]])
    return {
        "calib/cam_from_lidar": np.tile(np.eye(4), (NUM_CAMERAS, 1, 1)),
        "calib/intrinsics": np.tile(intrinsics, (NUM_CAMERAS, 1, 1)),
        "calib/image_size": np.tile(np.array(_IMAGE_WH, np.int32), (NUM_CAMERAS, 1)),
        "calib/global_from_lidar": global_from_lidar,
        "calib/timestamp_us": np.int64(timestamp_us),
    }
