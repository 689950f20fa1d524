"""Range image -> points, as the official v2 conversion computes them (pure functions, numpy, float64).

The steps are those of `lidar_utils.convert_range_image_to_point_cloud` with `range_image_utils`
(FORMATS.md section 2, DATASETS.md 2.3), for one return of one LiDAR of one frame:

1. inclination per row: `beam_inclination.values` when present, else `min + (i + 0.5) / H * (max - min)`;
   then reversed, so row 0 is the highest beam;
2. azimuth per column: `((W - j - 0.5) / W * 2 - 1) * pi - atan2(E[1, 0], E[0, 0])` (E = the extrinsic,
   vehicle <- LiDAR): column 0 looks backwards, azimuth decreases with the column;
3. `p = r (cos az cos incl, sin az cos incl, sin incl)`, then `p_vehicle = E[:3, :3] p + E[:3, 3]`;
4. TOP only: the per-pixel pose (roll, pitch, yaw, x, y, z) of `lidar_pose` gives `world <- vehicle` at
   the pixel's firing time, `R = Rz(yaw) Ry(pitch) Rx(roll)`, and `p = inv(world_from_vehicle) (R p_vehicle + t)`
   brings the point into the frame's vehicle frame (that of `vehicle_pose`);
5. points are the pixels of range > 0, in row-major order (row, then column).

The official code computes every pixel in float32 and then gathers; this computes the same formulas for
the kept pixels only, in float64, and rounds once to float32 at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import DataFileError

RANGE, INTENSITY, ELONGATION, NLZ = 0, 1, 2, 3  # channels of a LiDARComponent range image
POSE_CHANNELS = 6  # roll, pitch, yaw, x, y, z


@dataclass(frozen=True)
class LaserCalibration:
    """One LiDAR's calibration (a `lidar_calibration` row).

    Attributes:
        laser: LaserName (1 = TOP .. 5 = REAR).
        vehicle_from_lidar: (4, 4) float64 extrinsic.
        inclination_min, inclination_max: radians, used when `inclinations` is None.
        inclinations: (H,) float64 per-row beam pitch as stored (ascending), or None (uniform).
    """

    laser: int
    vehicle_from_lidar: np.ndarray
    inclination_min: float
    inclination_max: float
    inclinations: np.ndarray | None


@dataclass(frozen=True)
class ReturnPoints:
    """The points of one return of one LiDAR, in the frame's vehicle frame (row-major pixel order).

    Attributes:
        xyz: (N, 3) float32 metres.
        intensity, elongation, nlz: (N,) float32 channels 1..3 of the range image at the kept pixels.
        row, column: (N,) int32 pixel of each point (row 0 = highest beam).
        mask: (H, W) bool, the kept pixels (range > 0): gathers the label image the same way.
    """

    xyz: np.ndarray
    intensity: np.ndarray
    elongation: np.ndarray
    nlz: np.ndarray
    row: np.ndarray
    column: np.ndarray
    mask: np.ndarray


def row_inclinations(calibration: LaserCalibration, height: int, *, where: str) -> np.ndarray:
    """(H,) float64 inclination of each range-image row, row 0 the highest (step 1).

    Raises:
        DataFileError: the calibration stores a number of inclinations other than `height` (`where`
            names the frame and file).
    """
    if calibration.inclinations is not None:
        values = np.asarray(calibration.inclinations, dtype=np.float64)
        if values.shape != (height,):
            raise DataFileError(f"{where}: the range image has {height} rows but lidar_calibration of laser "
                                f"{calibration.laser} stores {values.size} beam inclinations; the files disagree "
                                "(re-download this segment's lidar and lidar_calibration components)")
    else:
        ratios = (np.arange(height, dtype=np.float64) + 0.5) / height
        values = calibration.inclination_min + ratios * (calibration.inclination_max - calibration.inclination_min)
    return values[::-1].copy()


def column_azimuths(vehicle_from_lidar: np.ndarray, width: int) -> np.ndarray:
    """(W,) float64 azimuth of each range-image column in the LiDAR frame (step 2)."""
    correction = np.arctan2(vehicle_from_lidar[1, 0], vehicle_from_lidar[0, 0])
    ratios = (width - np.arange(width, dtype=np.float64) - 0.5) / width
    return (ratios * 2.0 - 1.0) * np.pi - correction


def rotation_from_rpy(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) float64 `Rz(yaw) @ Ry(pitch) @ Rx(roll)` (`transform_utils.get_rotation_matrix`)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    out = np.empty(np.shape(roll) + (3, 3), dtype=np.float64)
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = -sp, cp * sr, cp * cr
    return out


def check_image(values: np.ndarray, channels: int, what: str, *, where: str) -> np.ndarray:
    """`values` as an (H, W, channels) image; DataFileError naming `where` when it is not one."""
    if values.ndim != 3 or values.shape[2] != channels or values.shape[0] < 1 or values.shape[1] < 1:
        raise DataFileError(f"{where}: {what} has shape {list(values.shape)}, expected [H, W, {channels}]")
    return values


def range_image_points(image: np.ndarray, calibration: LaserCalibration, *, pixel_pose: np.ndarray | None = None,
                       world_from_vehicle: np.ndarray | None = None, where: str = "range image") -> ReturnPoints:
    """The points of one return (steps 1-5 of the module docstring).

    Args:
        image: (H, W, 4) float32 range image (range, intensity, elongation, is_in_nlz).
        calibration: the LiDAR's calibration.
        pixel_pose: (H, W, 6) per-pixel pose (TOP's `lidar_pose`), or None (the other LiDARs: step 4 skipped).
        world_from_vehicle: (4, 4) the frame's vehicle pose; needed with `pixel_pose`.
        where: the frame and file, for messages.

    Raises:
        DataFileError: the image, the pose image or the calibration disagree in shape.
    """
    check_image(image, 4, "the range image", where=where)
    height, width = image.shape[:2]
    inclination = row_inclinations(calibration, height, where=where)
    azimuth = column_azimuths(calibration.vehicle_from_lidar, width)
    mask = image[..., RANGE] > 0
    rows, cols = np.nonzero(mask)  # row-major order, as tf.where gives
    r = image[rows, cols, RANGE].astype(np.float64)
    cos_incl = np.cos(inclination[rows])
    sensor = np.stack([r * cos_incl * np.cos(azimuth[cols]), r * cos_incl * np.sin(azimuth[cols]),
                       r * np.sin(inclination[rows])], axis=1)
    e = np.asarray(calibration.vehicle_from_lidar, dtype=np.float64)
    xyz = sensor @ e[:3, :3].T + e[:3, 3]
    if pixel_pose is not None:
        xyz = _into_frame(xyz, pixel_pose, rows, cols, (height, width), world_from_vehicle, where)
    channel = image[rows, cols].astype(np.float32)
    return ReturnPoints(xyz=xyz.astype(np.float32), intensity=np.ascontiguousarray(channel[:, INTENSITY]),
                        elongation=np.ascontiguousarray(channel[:, ELONGATION]),
                        nlz=np.ascontiguousarray(channel[:, NLZ]), row=rows.astype(np.int32),
                        column=cols.astype(np.int32), mask=mask)


def _into_frame(xyz: np.ndarray, pixel_pose: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int],
                world_from_vehicle: np.ndarray | None, where: str) -> np.ndarray:
    """Step 4: vehicle frame at each pixel's time -> world -> the frame's vehicle frame."""
    check_image(pixel_pose, POSE_CHANNELS, "the lidar_pose image", where=where)
    if pixel_pose.shape[:2] != shape:
        raise DataFileError(f"{where}: the lidar_pose image is {list(pixel_pose.shape[:2])} pixels but the range "
                            f"image {list(shape)}; the files disagree (re-download this segment)")
    if world_from_vehicle is None:
        raise ValueError("range_image_points: pixel_pose needs the frame's world_from_vehicle")
    pose = pixel_pose[rows, cols].astype(np.float64)
    rotation = rotation_from_rpy(pose[:, 0], pose[:, 1], pose[:, 2])
    world = np.einsum("nij,nj->ni", rotation, xyz) + pose[:, 3:6]
    frame = np.asarray(world_from_vehicle, dtype=np.float64)
    return (world - frame[:3, 3]) @ frame[:3, :3]  # rigid inverse: R^T (p - t)
