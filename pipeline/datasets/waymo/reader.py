"""One segment's component files, read frame by frame: poses, calibrations, range images, labels, JPEGs.

Each method reads only the columns it returns (and, through `parquet.ComponentFile`, only the row
groups holding the frame). What is small and shared by every frame of a segment (its vehicle poses, the
calibrations, the cameras' poses: a few kilobytes) is read once per segment and kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.waymo import columns as col
from superflow.pipeline.datasets.waymo.camera import CameraCalibration, check_rigid, intrinsic_matrix
from superflow.pipeline.datasets.waymo.parquet import ComponentFile, flat_values
from superflow.pipeline.datasets.waymo.range_image import LaserCalibration
from superflow.pipeline.datasets.waymo.segments import Segment


@dataclass(frozen=True)
class CameraPose:
    """What a frame's `camera_image` row says of the camera's motion: world <- vehicle at `timestamp_us`."""

    world_from_vehicle: np.ndarray
    timestamp_us: int


def _matrices(table: pa.Table, name: str, where: str) -> np.ndarray:
    """(R, 4, 4) float64 of a [16] transform column (float32 in some files, double as declared)."""
    values = flat_values(table.column(name), np.float64, where=f"{where} column {name}")
    if values.size != 16 * table.num_rows:
        raise DataFileError(f"{where}: column {name} holds {values.size} values for {table.num_rows} rows, not 16 each")
    return values.reshape(-1, 4, 4)


def image_values(table: pa.Table, values: str, shape: str, dtype: type, *, where: str) -> np.ndarray:
    """The one row's range image (values reshaped to its stored shape, row-major)."""
    dims = flat_values(table.column(shape), np.int64, where=f"{where} column {shape}")
    flat = flat_values(table.column(values), dtype, where=f"{where} column {values}")
    if dims.size != 3 or np.any(dims < 1) or flat.size != int(np.prod(dims)):
        raise DataFileError(f"{where}: {values} holds {flat.size} values but its shape says {dims.tolist()}; "
                            "the file is corrupt")
    return flat.reshape(tuple(int(d) for d in dims))


class SegmentReader:
    """The component files of one segment (see the module docstring)."""

    def __init__(self, segment: Segment) -> None:
        self.segment = segment
        self._files: dict[str, ComponentFile] = {}
        self._poses: dict[int, np.ndarray] | None = None
        self._lasers: dict[int, LaserCalibration] | None = None
        self._cameras: dict[int, CameraCalibration] | None = None
        self._camera_poses: dict[tuple[int, int], CameraPose] | None = None

    def file(self, component: col.Component) -> ComponentFile:
        if component.tag not in self._files:
            self._files[component.tag] = ComponentFile(self.segment.path(component), component, self.segment.name)
        return self._files[component.tag]

    def where(self, component: col.Component, timestamp: int | None = None) -> str:
        frame = f"frame {timestamp} of " if timestamp is not None else ""
        return f"{frame}segment {self.segment.name} ({self.segment.path(component)})"

    def world_from_vehicle(self, timestamp: int) -> np.ndarray:
        """The frame's vehicle pose (`vehicle_pose`, read once per segment)."""
        if self._poses is None:
            table, keys = self.file(col.VEHICLE_POSE).read_all([col.WORLD_FROM_VEHICLE])
            poses = _matrices(table, col.WORLD_FROM_VEHICLE, self.where(col.VEHICLE_POSE))
            self._poses = dict(zip(keys[col.TIMESTAMP].tolist(), poses))
        if timestamp not in self._poses:
            raise DataFileError(f"{self.where(col.VEHICLE_POSE, timestamp)}: no vehicle pose for this frame")
        return check_rigid(self._poses[timestamp], f"vehicle_pose of {self.where(col.VEHICLE_POSE, timestamp)}")

    def laser(self, laser: int) -> LaserCalibration:
        """One LiDAR's calibration (`lidar_calibration`, read once per segment)."""
        if self._lasers is None:
            names = [col.VEHICLE_FROM_LIDAR, col.INCLINATION_MIN, col.INCLINATION_MAX, col.INCLINATION_VALUES]
            table, keys = self.file(col.LIDAR_CALIBRATION).read_all(names)
            where = self.where(col.LIDAR_CALIBRATION)
            extrinsics = _matrices(table, col.VEHICLE_FROM_LIDAR, where)
            lows, highs = table.column(col.INCLINATION_MIN).to_pylist(), table.column(col.INCLINATION_MAX).to_pylist()
            values = table.column(col.INCLINATION_VALUES).to_pylist()
            self._lasers = {}
            for i, name in enumerate(keys[col.LASER].tolist()):
                self._lasers[name] = LaserCalibration(
                    name, check_rigid(extrinsics[i], f"the extrinsic of laser {name} in {where}"),
                    float(lows[i] if lows[i] is not None else np.nan), float(highs[i] if highs[i] is not None else np.nan),
                    None if values[i] is None else np.asarray(values[i], dtype=np.float64))
        if laser not in self._lasers:
            raise DataFileError(f"{self.where(col.LIDAR_CALIBRATION)}: no calibration of laser "
                                f"{col.LASER_NAMES.get(laser, laser)}")
        calibration = self._lasers[laser]
        if calibration.inclinations is None and not np.isfinite([calibration.inclination_min,
                                                                  calibration.inclination_max]).all():
            raise DataFileError(f"{self.where(col.LIDAR_CALIBRATION)}: laser {laser} has neither beam inclination "
                                "values nor a min and max")
        return calibration

    def camera(self, camera: int) -> CameraCalibration:
        """One camera's calibration (`camera_calibration`, read once per segment)."""
        if self._cameras is None:
            names = [*col.INTRINSICS, *col.DISTORTION, col.VEHICLE_FROM_CAMERA, col.CAMERA_WIDTH, col.CAMERA_HEIGHT,
                     col.SHUTTER_DIRECTION]
            table, keys = self.file(col.CAMERA_CALIBRATION).read_all(names)
            where = self.where(col.CAMERA_CALIBRATION)
            extrinsics = _matrices(table, col.VEHICLE_FROM_CAMERA, where)
            number = {n: np.asarray(table.column(n).to_numpy(zero_copy_only=False), dtype=np.float64)
                      for n in (*col.INTRINSICS, *col.DISTORTION, col.CAMERA_WIDTH, col.CAMERA_HEIGHT, col.SHUTTER_DIRECTION)}
            self._cameras = {}
            for i, name in enumerate(keys[col.CAMERA].tolist()):
                f_u, f_v, c_u, c_v = (number[n][i] for n in col.INTRINSICS)
                self._cameras[name] = CameraCalibration(
                    name, intrinsic_matrix(f_u, f_v, c_u, c_v), np.array([number[n][i] for n in col.DISTORTION]),
                    check_rigid(extrinsics[i], f"the extrinsic of camera {name} in {where}"),
                    int(number[col.CAMERA_WIDTH][i]), int(number[col.CAMERA_HEIGHT][i]),
                    int(number[col.SHUTTER_DIRECTION][i]))
        if camera not in self._cameras:
            raise DataFileError(f"{self.where(col.CAMERA_CALIBRATION)}: no calibration of camera "
                                f"{col.CAMERA_NAMES.get(camera, camera)}")
        return self._cameras[camera]

    def camera_pose(self, timestamp: int, camera: int) -> CameraPose:
        """The camera's pose and time in one frame (the pose columns of `camera_image`, read once per segment)."""
        if self._camera_poses is None:
            table, keys = self.file(col.CAMERA_IMAGE).read_all([col.CAMERA_POSE, col.POSE_TIMESTAMP])
            poses = _matrices(table, col.CAMERA_POSE, self.where(col.CAMERA_IMAGE))
            seconds = table.column(col.POSE_TIMESTAMP).to_pylist()
            pairs = zip(keys[col.TIMESTAMP].tolist(), keys[col.CAMERA].tolist())
            self._camera_poses = {k: CameraPose(p, int(round(float(s) * 1e6)) if s is not None else -1)
                                  for k, p, s in zip(pairs, poses, seconds)}
        pose = self._camera_poses.get((timestamp, camera))
        if pose is None or pose.timestamp_us < 0:
            raise DataFileError(f"{self.where(col.CAMERA_IMAGE, timestamp)}: no pose of camera "
                                f"{col.CAMERA_NAMES.get(camera, camera)} in this frame")
        where = f"camera {col.CAMERA_NAMES.get(camera, camera)} pose of {self.where(col.CAMERA_IMAGE, timestamp)}"
        return CameraPose(check_rigid(pose.world_from_vehicle, where), pose.timestamp_us)

    def range_images(self, component: col.Component, timestamp: int, laser: int, returns: tuple[int, ...],
                     dtype: type) -> dict[int, np.ndarray]:
        """Return -> (H, W, C) image of one LiDAR in one frame, for a range-image component."""
        names = [name for ret in returns for name in col.range_image(component, ret)]
        key = {col.TIMESTAMP: timestamp, col.LASER: laser}
        where = self.where(component, timestamp)
        table = self.file(component).read_key(key, names, what=f"laser {col.LASER_NAMES.get(laser, laser)} of this frame")
        return {ret: image_values(table.slice(0, 1), *col.range_image(component, ret), dtype, where=where)
                for ret in returns}

    def jpeg(self, timestamp: int, camera: int) -> bytes:
        """The JPEG bytes of one camera in one frame (only the image column of its row is read)."""
        table = self.file(col.CAMERA_IMAGE).read_key({col.TIMESTAMP: timestamp, col.CAMERA: camera}, [col.IMAGE],
                                                     what=f"camera {col.CAMERA_NAMES.get(camera, camera)} of this frame")
        value = table.column(col.IMAGE)[0].as_py()
        if not isinstance(value, bytes) or not value:
            raise DataFileError(f"{self.where(col.CAMERA_IMAGE, timestamp)}: camera {camera} has an empty image")
        return value
