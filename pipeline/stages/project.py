"""Stage `project`: point-to-pixel pairs of the keyframe cloud in every camera.

A pair says "point i of the sample's keyframe cloud lands at pixel (u, v) of camera c"; the projection
and its visibility rule are `superflow.pipeline.base.projection`.
"""

from __future__ import annotations

from superflow.pipeline.base.projection import PixelPairs, point_pixel_pairs
from superflow.pipeline.base.records import LidarScan
from superflow.pipeline.stages.calibrate import Calibration


def project_sample(scan: LidarScan, calibration: Calibration) -> PixelPairs:
    """Stage `project`: the keyframe cloud's point-to-pixel `pairs` (the cloud itself is the dataset's
    `scan`, which the stages that need its points read as it is)."""
    return point_pixel_pairs(scan.xyz, calibration.cameras())
