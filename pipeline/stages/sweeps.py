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
from superflow.pipeline.stages.unify import Superpoints, superpoint_ids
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
    keyframe: LidarScan,
    sweeps: Sequence[SweepCloud],
    cameras: Sequence[CameraGeometry],
    results: Sequence[SuperpixelResult],
    segment_ids: Sequence[np.ndarray],
    keyframe_superpoint: np.ndarray | None = None,
) -> DenseCloud:
    """Aggregate the sweeps into the keyframe frame and give every point its superpoint.

    Args:
        keyframe: the keyframe cloud in its LiDAR frame.
        sweeps: the previous sweeps to add, nearest first.
        cameras: the keyframe's cameras (projection of the dense cloud uses the keyframe's images).
        results: the keyframe's per-camera superpixels.
        segment_ids: per camera, the unified id of each of its segments (`unify.segment_superpixels`).
        keyframe_superpoint: (N,) the keyframe points' superpoints as `unify` gave them (the same rule on
            the same points), so only the sweeps' points are projected; None projects all of them.
    """
    n = len(keyframe)
    xyz = [keyframe.xyz.astype(np.float64)]
    intensity = [keyframe.intensity]
    lags = [np.zeros(n, dtype=np.float32)]
    for sweep in sweeps:
        xyz.append(transform_points(sweep.lidar_from_sweep, sweep.xyz))
        intensity.append(sweep.intensity)
        lags.append(np.full(sweep.xyz.shape[0], sweep.time_lag_s, dtype=np.float32))
    all_xyz = np.concatenate(xyz, axis=0)
    if keyframe_superpoint is None:
        superpoint = superpoint_ids(all_xyz.shape[0], point_pixel_pairs(all_xyz, cameras), results, segment_ids)
    else:
        if keyframe_superpoint.shape != (n,):
            raise StageError(f"keyframe_superpoint has shape {keyframe_superpoint.shape}, expected ({n},)")
        swept = all_xyz[n:]
        swept_ids = superpoint_ids(swept.shape[0], point_pixel_pairs(swept, cameras), results, segment_ids)
        superpoint = np.concatenate([keyframe_superpoint.astype(np.int32, copy=False), swept_ids])
    return DenseCloud(
        xyz=all_xyz.astype(np.float32),
        intensity=np.concatenate(intensity).astype(np.float32),
        time_lag_s=np.concatenate(lags),
        superpoint=superpoint,
        num_sweeps=len(sweeps),
    )


def aggregate_sweeps(scan: LidarScan, sweeps: tuple[SweepCloud, ...], calibration: Calibration,
                     superpixels: SampleSuperpixels, superpoints: Superpoints) -> DenseCloud:
    """Stage `sweeps`: keyframe + its K previous sweeps in the keyframe frame, with superpoints.

    The keyframe's own points were projected and assigned by project/unify: their ids are reused.
    """
    return dense_cloud(scan, sweeps, calibration.cameras(), superpixels.results, superpoints.segment_superpixel,
                       keyframe_superpoint=superpoints.superpoint)
