"""The synthetic Waymo vehicle: five LiDARs (TOP with its own beam table), five distorted rolling-shutter
cameras, their firing times, and the camera models the writer renders and projects with.

Frames as in Waymo: vehicle x forward, y left, z up; a LiDAR's frame rotated by its extrinsic; camera
frame x forward, y left, z up (`optical_from_camera` turns it into x right, y down, z forward, where
pixels are computed). Everything here is written from the facts of FORMATS.md section 2, not from the
adapter's code, so the adapter's tests compare two independent computations:

- a range image has H rows (row 0 the highest beam: the stored ascending inclinations reversed) and W
  columns; column j looks at vehicle azimuth pi - (2 j + 1) pi / W (backwards first, turning clockwise
  seen from above), i.e. at that azimuth minus the LiDAR's yaw in its own frame;
- TOP turns once per frame (0.1 s): column j fires at t0 + (j + 0.5) / W * 0.1 s, so each pixel has the
  vehicle pose of its firing time (`lidar_pose`); the frame's pose (`vehicle_pose`) is the one at
  mid-frame; the other LiDARs are cast from the mid-frame pose (they have no per-pixel pose);
- a camera's rows are read out top to bottom over `READOUT_S`, row v at `row_time(v)`, and its
  `pose_timestamp` is the middle of the readout, when TOP looks along the camera's axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.geometry import transform_from
from superflow.synth.transforms import rotation_x, rotation_y, rotation_z

FRAME_S = 0.1
READOUT_S = 0.03
EXPOSURE_S = 0.005
OPTICAL_FROM_CAMERA = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
# TOP's beams, ascending (the order `beam_inclination.values` stores): denser near the horizon, as the real one.
TOP_PITCH_DEG = np.concatenate([np.linspace(-17.6, -6.0, 8), np.linspace(-5.2, 2.4, 12)])
# laser, name, translation, yaw deg, inclination min/max deg (uniform), rows, columns, max range
_SHORT = ((2, "FRONT", (4.07, 0.0, 0.69), 0.0), (3, "SIDE_LEFT", (3.25, 1.03, 0.98), 90.0),
          (4, "SIDE_RIGHT", (3.25, -1.03, 0.98), -90.0), (5, "REAR", (-1.15, 0.0, 0.98), 180.0))
# camera, name, yaw deg, translation, width fraction of the image size, aspect (H / W)
_CAMERAS = ((1, "FRONT", 0.0, (1.54, -0.02, 2.12), 1280 / 1920), (2, "FRONT_LEFT", 45.0, (1.49, 0.10, 2.11), 1280 / 1920),
            (3, "FRONT_RIGHT", -45.0, (1.49, -0.10, 2.11), 1280 / 1920), (4, "SIDE_LEFT", 90.0, (1.43, 0.12, 2.11), 886 / 1920),
            (5, "SIDE_RIGHT", -90.0, (1.43, -0.12, 2.11), 886 / 1920))
DISTORTION = np.array([-0.045, 0.012, 4e-4, -3e-4, 0.0])


@dataclass(frozen=True)
class Laser:
    """One LiDAR: extrinsic (vehicle <- LiDAR), beam pitches (H,) ascending (stored as `values` when
    `store_values`, else only their min/max: uniform beams), W columns and the maximum range."""

    laser: int
    name: str
    vehicle_from_lidar: np.ndarray
    pitches: np.ndarray
    store_values: bool
    width: int
    max_range_m: float

    @property
    def height(self) -> int:
        return int(self.pitches.size)

    def ray_grid(self) -> np.ndarray:
        """(H, W, 3) unit ray directions in the LiDAR frame, rows and columns as the range image has them."""
        yaw = np.arctan2(self.vehicle_from_lidar[1, 0], self.vehicle_from_lidar[0, 0])
        azimuth = np.pi - (2.0 * np.arange(self.width) + 1.0) * np.pi / self.width - yaw
        pitch = self.pitches[::-1][:, None]
        return np.stack([np.cos(pitch) * np.cos(azimuth), np.cos(pitch) * np.sin(azimuth),
                         np.broadcast_to(np.sin(pitch), (self.height, self.width))], axis=-1)

    def column_time_s(self, t0_s: float) -> np.ndarray:
        """(W,) firing time of each column (TOP turns once per frame; see the module docstring)."""
        return t0_s + (np.arange(self.width) + 0.5) / self.width * FRAME_S


@dataclass(frozen=True)
class Camera:
    """One camera: K, distortion (k1, k2, p1, p2, k3), extrinsic (vehicle <- camera, Waymo axes), size
    and the offset of its mid-readout from the frame start."""

    camera: int
    name: str
    width: int
    height: int
    intrinsics: np.ndarray
    distortion: np.ndarray
    vehicle_from_camera: np.ndarray
    mid_offset_s: float

    def row_time_s(self, t0_s: float, row: np.ndarray | float) -> np.ndarray:
        """Exposure time of image row(s) `row` (float rows allowed) of the frame starting at t0."""
        return t0_s + self.mid_offset_s + (np.asarray(row, dtype=np.float64) + 0.5 - self.height / 2) / self.height * READOUT_S

    def pose_time_s(self, t0_s: float) -> float:
        return t0_s + self.mid_offset_s

    def pixel_rays(self, rows: np.ndarray) -> np.ndarray:
        """(len(rows), W, 3) optical-frame rays (z = 1) through the centres of the given rows' pixels."""
        k = self.intrinsics
        xd = (np.arange(self.width) + 0.5 - k[0, 2]) / k[0, 0]
        yd = (np.asarray(rows, dtype=np.float64) + 0.5 - k[1, 2]) / k[1, 1]
        x, y = undistort(*np.meshgrid(xd, yd), self.distortion)
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def pixel_of(self, optical: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) pixel coordinates (pixel (0, 0) at the top-left corner) of (N, 3) optical-frame points."""
        xd, yd = lens(optical[:, 0] / optical[:, 2], optical[:, 1] / optical[:, 2], self.distortion)
        k = self.intrinsics
        return k[0, 0] * xd + k[0, 2], k[1, 1] * yd + k[1, 2]


def lens(x: np.ndarray, y: np.ndarray, distortion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Waymo's lens model on normalised coordinates (`camera_model.cc`, DATASETS.md 2.6 step 3)."""
    k1, k2, p1, p2, k3 = (float(v) for v in distortion)
    r2 = x * x + y * y
    d = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    return x * d + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * d + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y


def undistort(xd: np.ndarray, yd: np.ndarray, distortion: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates whose distortion is (xd, yd) (fixed-point iteration; mild lenses converge)."""
    k1, k2, p1, p2, k3 = (float(v) for v in distortion)
    x, y = np.array(xd, dtype=np.float64), np.array(yd, dtype=np.float64)
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x = (xd - (2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x))) / radial
        y = (yd - (p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)) / radial
    return x, y


def top_laser(*, rows: int, columns: int) -> Laser:
    """TOP, mounted on the roof with a yaw (so the azimuth correction matters) and a slight tilt."""
    pitches = np.deg2rad(TOP_PITCH_DEG if rows == TOP_PITCH_DEG.size else np.linspace(-17.6, 2.4, rows))
    rotation = rotation_z(2.61) @ rotation_y(0.004) @ rotation_x(-0.006)
    return Laser(1, "TOP", transform_from(rotation, [1.43, 0.0, 2.18]), pitches, True, columns, 75.0)


def short_lasers(*, rows: int, columns: int) -> tuple[Laser, ...]:
    """FRONT, SIDE_LEFT, SIDE_RIGHT, REAR: uniform beams from -60 to +20 degrees (only min/max stored)."""
    ratios = (np.arange(rows) + 0.5) / rows
    pitches = np.deg2rad(-60.0 + ratios * 80.0)
    return tuple(Laser(laser, name, transform_from(rotation_z(np.deg2rad(yaw)), translation), pitches, False, columns, 20.0)
                 for laser, name, translation, yaw in _SHORT)


def cameras(*, width: int) -> tuple[Camera, ...]:
    """The five cameras for images `width` pixels wide (heights keep Waymo's 1920x1280 / 1920x886)."""
    out = []
    for camera, name, yaw_deg, translation, aspect in _CAMERAS:
        height = max(8, int(round(width * aspect)))
        f = width * 2055.0 / 1920.0
        k = np.array([[f, 0.0, width * 0.503], [0.0, f * 1.001, height * 0.497], [0.0, 0.0, 1.0]])
        tilt = rotation_y(np.deg2rad(1.0 + 0.3 * camera)) @ rotation_x(np.deg2rad(0.2 * (camera - 3)))
        vehicle_from_camera = transform_from(rotation_z(np.deg2rad(yaw_deg)) @ tilt, translation)
        # Mid-readout when TOP's beam points along the camera axis (vehicle azimuth yaw).
        mid = ((np.pi - np.deg2rad(yaw_deg)) / (2.0 * np.pi)) * FRAME_S
        out.append(Camera(camera, name, width, height, k, DISTORTION.copy(), vehicle_from_camera, mid))
    return tuple(out)


def rpy_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) with rotation = Rz(yaw) Ry(pitch) Rx(roll)."""
    return (float(np.arctan2(rotation[2, 1], rotation[2, 2])), float(np.arcsin(-np.clip(rotation[2, 0], -1.0, 1.0))),
            float(np.arctan2(rotation[1, 0], rotation[0, 0])))
