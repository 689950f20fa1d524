"""The five Waymo cameras as the pipeline's `CameraFrame`s: the projection model this adapter uses.

Waymo's camera frame is x forward, y left, z up, and its model (`camera_model.cc`, DATASETS.md 2.6) is
`u_n = -y / x`, `v_n = -z / x`, Brown-Conrady distortion (k1, k2, p1, p2, k3), then `f u + c`. In the
pipeline's optical frame (x right, y down, z forward: `x_o = -y`, `y_o = -z`, `z_o = x`) that is exactly
the pinhole K = [[f_u, 0, c_u], [0, f_v, c_v], [0, 0, 1]] after the same distortion, which
`superflow.pipeline.base.geometry.project_to_image` applies.

Motion: the **global-shutter approximation**. The whole image is taken at the camera's
`pose_timestamp`, with the vehicle pose `camera_image.pose.transform` (world <- vehicle at that time):

    cam_from_lidar = optical_from_camera @ camera_from_vehicle @ inv(world_from_vehicle(camera))
                     @ world_from_vehicle(frame)

("lidar" here is the frame's vehicle frame, where the adapter puts the points). The official model
also follows the rolling shutter (each image row read at its own time, with the camera's velocity);
`lidar_camera_projection` holds those exact projections where the dataset ships it, and
`benchmarks/bench_waymo.py --projection` measures how far the two disagree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import CalibrationError
from superflow.pipeline.base.geometry import invert_transform

# Rows: optical x, y, z in Waymo camera axes (x forward, y left, z up).
OPTICAL_FROM_CAMERA = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0],
                                [0.0, 0.0, 0.0, 1.0]])
RIGID_TOLERANCE = 1e-4


@dataclass(frozen=True)
class CameraCalibration:
    """One camera's calibration (a `camera_calibration` row).

    Attributes:
        camera: CameraName (1 = FRONT .. 5 = SIDE_RIGHT).
        intrinsics: (3, 3) float64 K in pixels (pixel (0, 0) is the top-left corner of the image).
        distortion: (5,) float64 k1, k2, p1, p2, k3.
        vehicle_from_camera: (4, 4) float64 extrinsic (Waymo camera axes).
        width, height: image size in pixels.
        shutter_direction: `rolling_shutter_direction` (5 = GLOBAL_SHUTTER).
    """

    camera: int
    intrinsics: np.ndarray
    distortion: np.ndarray
    vehicle_from_camera: np.ndarray
    width: int
    height: int
    shutter_direction: int


def intrinsic_matrix(f_u: float, f_v: float, c_u: float, c_v: float) -> np.ndarray:
    """K of the optical frame from Waymo's four intrinsics."""
    return np.array([[f_u, 0.0, c_u], [0.0, f_v, c_v], [0.0, 0.0, 1.0]], dtype=np.float64)


def check_rigid(transform: np.ndarray, what: str) -> np.ndarray:
    """A (4, 4) float64 rigid transform, or CalibrationError naming `what`."""
    t = np.asarray(transform, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise CalibrationError(f"{what} is not a finite 4x4 matrix")
    rotation = t[:3, :3]
    if (not np.allclose(rotation.T @ rotation, np.eye(3), atol=RIGID_TOLERANCE) or np.linalg.det(rotation) < 0
            or not np.allclose(t[3], [0.0, 0.0, 0.0, 1.0])):
        raise CalibrationError(f"{what} is not a rigid transform (rotation not orthonormal or bottom row not 0 0 0 1)")
    return t


def cam_from_frame(calibration: CameraCalibration, world_from_vehicle_camera: np.ndarray,
                   world_from_vehicle_frame: np.ndarray) -> np.ndarray:
    """(4, 4) optical camera frame <- the frame's vehicle frame, under the global-shutter approximation."""
    vehicle_now_from_frame = invert_transform(world_from_vehicle_camera) @ world_from_vehicle_frame
    return OPTICAL_FROM_CAMERA @ invert_transform(calibration.vehicle_from_camera) @ vehicle_now_from_frame
