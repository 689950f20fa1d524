"""Stage `sweeps`: the dense cloud of Section 4.2 (Eq. 3) with its superpoints.

The dense cloud is the keyframe cloud followed by its K previous sweeps (nearest first), each
motion-compensated into the keyframe's LiDAR frame with `lidar_from_sweep` (the paper's Gamma_{s->t}).
Its first N points are the keyframe cloud itself, unchanged, so a trainer can slice the sparse cloud
out of the dense one. Superpoint ids come from the keyframe's superpixels: every dense point is projected
into the keyframe's cameras and takes the id of the largest-area instance it lands in (the same rule
as `unify`), so moving objects smear a little, as in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.geometry import transform_points
from superflow.pipeline.base.projection import CameraGeometry, point_pixel_pairs
from superflow.pipeline.base.records import LidarScan, SweepCloud
from superflow.pipeline.stages.calibrate import Calibration
from superflow.pipeline.stages.superpixels import SampleSuperpixels
from superflow.pipeline.stages.unify import SuperpixelTable, Superpoints, aligned_results, assign_superpoints
from superflow.pipeline.superpixels.result import SuperpixelResult


@dataclass(frozen=True)
class DenseCloud:
    """The keyframe plus its motion-compensated sweeps.

    Attributes:
        xyz: (M, 3) float32, keyframe LiDAR frame, metres.
        intensity: (M,) float32.
        time_lag_s: (M,) float32, 0 for the keyframe's own points.
        superpoint: (M,) int32 unified superpixel id, -1 where no keyframe camera sees the point.
    """

    xyz: np.ndarray
    intensity: np.ndarray
    time_lag_s: np.ndarray
    superpoint: np.ndarray
    num_sweeps: int = 0


def dense_cloud(
    keyframe: np.ndarray,
    sweeps: Sequence[SweepCloud],
    cameras: Sequence[CameraGeometry],
    results: Sequence[SuperpixelResult],
    table: SuperpixelTable,
    keyframe_superpoint: np.ndarray | None = None,
) -> DenseCloud:
    """Aggregate the sweeps into the keyframe frame and give every point its superpoint.

    Args:
        keyframe: (N, 5) float32 keyframe cloud in its LiDAR frame.
        sweeps: the previous sweeps to add, nearest first.
        cameras: the keyframe's cameras (projection of the dense cloud uses the keyframe's images).
        results: the keyframe's per-camera superpixels.
        table: the keyframe's unified superpixel table.
        keyframe_superpoint: (N,) the keyframe points' superpoints as `unify` gave them (the same rule on
            the same points), so only the sweeps' points are projected; None projects all of them.
    """
    xyz = [keyframe[:, :3].astype(np.float64)]
    intensity = [keyframe[:, 3]]
    lags = [np.zeros(keyframe.shape[0], dtype=np.float32)]
    for sweep in sweeps:
        xyz.append(transform_points(sweep.lidar_from_sweep, sweep.points[:, :3]))
        intensity.append(sweep.points[:, 3])
        lags.append(np.full(sweep.points.shape[0], sweep.time_lag_s, dtype=np.float32))
    all_xyz = np.concatenate(xyz, axis=0)
    if keyframe_superpoint is None:
        superpoint = assign_superpoints(all_xyz.shape[0], point_pixel_pairs(all_xyz, cameras), results, table)
    else:
        if keyframe_superpoint.shape != (keyframe.shape[0],):
            raise StageError(f"keyframe_superpoint has shape {keyframe_superpoint.shape}, expected ({keyframe.shape[0]},)")
        swept = all_xyz[keyframe.shape[0] :]
        swept_ids = assign_superpoints(swept.shape[0], point_pixel_pairs(swept, cameras), results, table)
        superpoint = np.concatenate([keyframe_superpoint.astype(np.int32, copy=False), swept_ids])
    return DenseCloud(
        xyz=all_xyz.astype(np.float32),
        intensity=np.concatenate(intensity).astype(np.float32),
        time_lag_s=np.concatenate(lags),
        superpoint=superpoint,
        num_sweeps=len(sweeps),
    )


def aggregate_sweeps(points: LidarScan, sweeps: tuple[SweepCloud, ...], calibration: Calibration,
                     superpixels: SampleSuperpixels, superpoints: Superpoints) -> DenseCloud:
    """Stage `sweeps`: keyframe + its K previous sweeps in the keyframe frame, with superpoints.

    The keyframe's own points were projected and assigned by project/unify: their ids are reused.
    """
    keyframe = np.column_stack([points.xyz, points.intensity, points.ring.astype(np.float32)]).astype(np.float32)
    return dense_cloud(keyframe, sweeps, calibration.cameras(), aligned_results(superpixels, superpoints),
                       superpoints.table, keyframe_superpoint=superpoints.superpoint)
