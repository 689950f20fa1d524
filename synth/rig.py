"""The nuScenes-like sensor rig: one 32-beam LiDAR and six cameras, their calibration and trigger times.

Frames (as in nuScenes): ego x forward, y left, z up, origin on the ground; LiDAR x right, y forward,
z up (rotated -90 deg about z from the ego, mounted 1.84 m up); camera x right, y down, z forward.
Intrinsics are the nuScenes values at 1600x900, scaled to the requested image size.

Trigger model: the LiDAR spins clockwise (seen from above) at 20 Hz and its timestamp is the end of the
sweep, when the beam points at `LIDAR_SWEEP_END_YAW_DEG` in the ego frame; each camera fires as the beam
crosses its optical axis, so a camera's timestamp precedes the LiDAR keyframe's by 0..50 ms
(FRONT_LEFT ~ -42 ms ... BACK_LEFT ~ -1 ms, close to real nuScenes keyframes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.geometry import transform_from
from superflow.synth.transforms import rotation_x, rotation_y, rotation_z

SWEEP_PERIOD_US = 50_000
LIDAR_SWEEP_END_YAW_DEG = 112.0
LIDAR_CHANNEL = "LIDAR_TOP"
# HDL-32E: 32 beams from -30.67 to +10.67 deg in 4/3 deg steps; ring 0 is the lowest beam.
BEAM_ELEVATIONS_DEG: np.ndarray = -30.67 + (4.0 / 3.0) * np.arange(32)

# channel, yaw in ego frame (deg), translation in ego frame (m), fx, cx, cy at 1600x900.
_CAMERAS: tuple[tuple[str, float, tuple[float, float, float], float, float, float], ...] = (
    ("CAM_FRONT", 0.0, (1.70, 0.016, 1.51), 1266.4, 816.3, 491.5),
    ("CAM_FRONT_RIGHT", -55.0, (1.55, -0.493, 1.50), 1260.8, 808.0, 495.3),
    ("CAM_BACK_RIGHT", -110.0, (1.01, -0.481, 1.56), 1259.5, 807.3, 501.2),
    ("CAM_BACK", 180.0, (0.03, 0.004, 1.58), 809.2, 829.2, 481.8),
    ("CAM_BACK_LEFT", 110.0, (1.04, 0.485, 1.59), 1256.7, 792.1, 492.8),
    ("CAM_FRONT_LEFT", 55.0, (1.52, 0.495, 1.51), 1272.6, 826.6, 479.8),
)
CAMERA_CHANNELS: tuple[str, ...] = tuple(c[0] for c in _CAMERAS)

# Camera axes (x right, y down, z forward) expressed in an un-yawed ego frame (x fwd, y left, z up).
_EGO_FROM_CAM_AXES = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraModel:
    """One pinhole camera: `intrinsics` (3, 3) float64 for an image of `width` x `height` pixels,
    `ego_from_camera` (4, 4) float64, and the trigger offset (<= 0 us) relative to the LiDAR keyframe."""

    channel: str
    width: int
    height: int
    intrinsics: np.ndarray
    ego_from_camera: np.ndarray
    trigger_offset_us: int


@dataclass(frozen=True)
class LidarModel:
    """The spinning LiDAR: `ego_from_lidar` (4, 4) float64, beam elevations (B,) rad (ring order),
    `azimuth_steps` firings per revolution and the maximum range in metres."""

    ego_from_lidar: np.ndarray
    elevations_rad: np.ndarray
    azimuth_steps: int
    max_range_m: float


@dataclass(frozen=True)
class SensorRig:
    """All sensors of the synthetic vehicle."""

    lidar: LidarModel
    cameras: tuple[CameraModel, ...]


def trigger_offset_us(camera_yaw_deg: float) -> int:
    """Camera timestamp minus LiDAR timestamp (us, in (-50000, 0]) for a camera looking at `camera_yaw_deg`."""
    behind = (camera_yaw_deg - LIDAR_SWEEP_END_YAW_DEG) % 360.0
    return -int(round(SWEEP_PERIOD_US * behind / 360.0))


def _camera(spec: tuple[str, float, tuple[float, float, float], float, float, float], width: int, height: int,
            tilt_rad: float) -> CameraModel:
    channel, yaw_deg, translation, fx, cx, cy = spec
    sx, sy = width / 1600.0, height / 900.0
    intrinsics = np.array([[fx * sx, 0.0, cx * sx], [0.0, fx * sy, cy * sy], [0.0, 0.0, 1.0]])
    # A small mounting pitch/roll, as real calibrations have, so that consumers cannot rely on perfect axes.
    rotation = rotation_z(np.deg2rad(yaw_deg)) @ rotation_y(tilt_rad) @ rotation_x(-0.5 * tilt_rad) @ _EGO_FROM_CAM_AXES
    return CameraModel(channel, width, height, intrinsics, transform_from(rotation, translation),
                       trigger_offset_us(yaw_deg))


def build_rig(*, width: int, height: int, azimuth_steps: int, max_range_m: float) -> SensorRig:
    """The rig for one image size and LiDAR azimuth resolution (the same for every scene)."""
    lidar_rotation = rotation_z(-np.pi / 2.0) @ rotation_x(np.deg2rad(0.6)) @ rotation_y(np.deg2rad(-0.4))
    lidar = LidarModel(
        ego_from_lidar=transform_from(lidar_rotation, [0.94, 0.0, 1.84]),
        elevations_rad=np.deg2rad(BEAM_ELEVATIONS_DEG),
        azimuth_steps=azimuth_steps,
        max_range_m=max_range_m,
    )
    tilts = np.deg2rad([0.4, -0.3, 0.5, -0.2, 0.3, -0.4])
    cameras = tuple(_camera(spec, width, height, float(t)) for spec, t in zip(_CAMERAS, tilts))
    return SensorRig(lidar=lidar, cameras=cameras)


def lidar_ray_grid(lidar: LidarModel) -> np.ndarray:
    """Unit ray directions in the LiDAR frame, (B, A, 3) float64: row = ring (lowest beam first),
    column j = azimuth 2*pi*j/A measured counter-clockwise from the LiDAR x axis."""
    azimuth = 2.0 * np.pi * np.arange(lidar.azimuth_steps) / lidar.azimuth_steps
    elev = lidar.elevations_rad[:, None]
    return np.stack(
        [np.cos(elev) * np.cos(azimuth)[None, :], np.cos(elev) * np.sin(azimuth)[None, :],
         np.broadcast_to(np.sin(elev), (elev.shape[0], azimuth.shape[0]))],
        axis=-1,
    )


def camera_ray_grid(camera: CameraModel) -> np.ndarray:
    """Ray directions through pixel centres in the camera frame, (H, W, 3) float64 with z = 1
    (so a ray parameter equals camera depth). Pixel (row v, col u) covers [u, u+1) x [v, v+1)."""
    k = camera.intrinsics
    u = (np.arange(camera.width) + 0.5 - k[0, 2]) / k[0, 0]
    v = (np.arange(camera.height) + 0.5 - k[1, 2]) / k[1, 1]
    grid = np.empty((camera.height, camera.width, 3))
    grid[..., 0] = u[None, :]
    grid[..., 1] = v[:, None]
    grid[..., 2] = 1.0
    return grid
