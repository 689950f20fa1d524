"""LiDAR scans of the synthetic world for any spinning sensor: what the KITTI-family writers
(`scribblekitti.py` reuses `kitti.py` whole; `semanticposs.py`, `semanticstf.py`) cast their scans from.

`world_scans(scene, scans, seed=..., lidar=...)` drives the ego of synthetic scene `scene` at
`period_s` and ray-casts one scan per pose, as `kitti.py` does for its velodyne, with any beam layout
and azimuth resolution. Each `WorldScan` carries, besides the points in the LiDAR frame (x forward,
y left, z up, the lift of `lidar.ego_from_lidar` above the ground), the range-image cell of every
point (its beam and azimuth column) and its raw SemanticKITTI label (`kitti.kitti_labels`: moving
objects, riders, trunks and lane paint distinguished, instance ids in the upper 16 bits), from which a
writer derives its own dataset's label ids.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.geometry import invert_transform, transform_from
from superflow.synth.kitti import LIDAR_MAX_RANGE_M, RANGE_NOISE_M, WORLD_BLOCK_S, kitti_labels
from superflow.synth.render import simulate_sweep
from superflow.synth.rig import LidarModel, lidar_ray_grid
from superflow.synth.snapshot import snapshotter
from superflow.synth.world import build_scene_world


@dataclass(frozen=True)
class WorldScan:
    """One ray-cast scan.

    Attributes:
        xyz: (N, 3) float32 metres in the LiDAR frame.
        intensity: (N,) float32 0..255 integers (the synthetic reflectivity byte).
        ring: (N,) int64 beam, 0 = the lowest.
        column: (N,) int64 azimuth column 0..A-1 (counter-clockwise from x).
        raw_class: (N,) uint8 synthetic (nuScenes-lidarseg) raw class.
        kitti: (N,) uint32 raw SemanticKITTI label words (instance id << 16 for things).
        velo0_from_velo: (4, 4) float64 true pose of this scan in the scene's first scan's LiDAR frame.
    """

    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    column: np.ndarray
    raw_class: np.ndarray
    kitti: np.ndarray
    velo0_from_velo: np.ndarray


def lidar_model(elevations_deg: np.ndarray, *, azimuth_steps: int, height_m: float) -> LidarModel:
    """A spinning LiDAR with the given beam elevations (lowest first), mounted `height_m` above the ground
    with the LiDAR frame parallel to the ego frame."""
    return LidarModel(ego_from_lidar=transform_from(np.eye(3), [0.0, 0.0, height_m]),
                      elevations_rad=np.deg2rad(np.asarray(elevations_deg, dtype=np.float64)),
                      azimuth_steps=azimuth_steps, max_range_m=LIDAR_MAX_RANGE_M)


def world_scans(scene: int, scans: int, *, seed: int, lidar: LidarModel, period_s: float = 0.1,
                start_s: float = 0.0) -> Iterator[WorldScan]:
    """`scans` scans of synthetic scene `scene`, `period_s` apart from `start_s`; same arguments, same scans."""
    # As in kitti.py: the world's extent depends on the duration, so round it up to whole blocks.
    duration = WORLD_BLOCK_S * math.ceil((start_s + scans * period_s + 1.0) / WORLD_BLOCK_S)
    world = build_scene_world(seed, scene, duration)
    snap = snapshotter(world)
    rays = lidar_ray_grid(lidar)
    times = start_s + period_s * np.arange(scans)
    global_from_velo = np.array([world.ego.global_from_object(world.curve, float(t)) @ lidar.ego_from_lidar
                                 for t in times])
    velo0_from_velo = invert_transform(global_from_velo[0])[None] @ global_from_velo
    step = 2.0 * np.pi / lidar.azimuth_steps
    for i, t in enumerate(times):
        rng = np.random.default_rng([seed, scene, i, 23])
        prims = snap.at(float(t))
        sweep = simulate_sweep(lidar, rays, global_from_velo[i], prims, world.layout, rng, RANGE_NOISE_M)
        xyz = sweep.points[:, :3].astype(np.float64)
        xyz_global = xyz @ global_from_velo[i, :3, :3].T + global_from_velo[i, :3, 3]
        azimuth = np.arctan2(xyz[:, 1], xyz[:, 0]) % (2.0 * np.pi)
        yield WorldScan(
            xyz=sweep.points[:, :3].copy(), intensity=sweep.points[:, 3].copy(),
            ring=sweep.points[:, 4].astype(np.int64),
            column=np.rint(azimuth / step).astype(np.int64) % lidar.azimuth_steps,
            raw_class=sweep.raw_class, kitti=kitti_labels(sweep.raw_class, sweep.instance, xyz_global, world, prims),
            velo0_from_velo=velo0_from_velo[i],
        )
