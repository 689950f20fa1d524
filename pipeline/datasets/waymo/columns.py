"""The Waymo Open Dataset v2 Parquet layout: component tags, the columns this adapter reads, sensor enums.

Facts (FORMATS.md section 2, shared/data/waymo_v2_schemas_from_code.txt): one file per component per
segment, `{root}/{tag}/{segment_context_name}.parquet`; key columns `key.<name>`; data columns
`[<ComponentClass>].<field>.<subfield>`. Only the columns named here are ever read.
"""

from __future__ import annotations

from dataclasses import dataclass

SEGMENT = "key.segment_context_name"
TIMESTAMP = "key.frame_timestamp_micros"
LASER = "key.laser_name"
CAMERA = "key.camera_name"

# LaserName and CameraName (dataset.proto, v2/perception/lidar.py, camera_image.py); 0 is UNKNOWN.
LASER_NAMES: dict[int, str] = {1: "TOP", 2: "FRONT", 3: "SIDE_LEFT", 4: "SIDE_RIGHT", 5: "REAR"}
CAMERA_NAMES: dict[int, str] = {1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT"}
TOP = 1
LIDAR_RETURNS = (1, 2)
# CameraCalibrationComponent.rolling_shutter_direction (v2/perception/context.py).
GLOBAL_SHUTTER = 5


@dataclass(frozen=True)
class Component:
    """One component: its folder (tag), its class (the column prefix) and its key columns."""

    tag: str
    cls: str
    keys: tuple[str, ...]

    def column(self, field: str) -> str:
        """The data column `[<cls>].<field>`."""
        return f"[{self.cls}].{field}"


LIDAR = Component("lidar", "LiDARComponent", (SEGMENT, TIMESTAMP, LASER))
LIDAR_POSE = Component("lidar_pose", "LiDARPoseComponent", (SEGMENT, TIMESTAMP, LASER))
LIDAR_SEGMENTATION = Component("lidar_segmentation", "LiDARSegmentationLabelComponent", (SEGMENT, TIMESTAMP, LASER))
LIDAR_CALIBRATION = Component("lidar_calibration", "LiDARCalibrationComponent", (SEGMENT, LASER))
LIDAR_CAMERA_PROJECTION = Component("lidar_camera_projection", "LiDARCameraProjectionComponent",
                                    (SEGMENT, TIMESTAMP, LASER))
VEHICLE_POSE = Component("vehicle_pose", "VehiclePoseComponent", (SEGMENT, TIMESTAMP))
CAMERA_IMAGE = Component("camera_image", "CameraImageComponent", (SEGMENT, TIMESTAMP, CAMERA))
CAMERA_CALIBRATION = Component("camera_calibration", "CameraCalibrationComponent", (SEGMENT, CAMERA))

# What every frame needs (points, poses, calibration), and what the cameras add.
LIDAR_COMPONENTS = (LIDAR, LIDAR_POSE, LIDAR_CALIBRATION, VEHICLE_POSE)
CAMERA_COMPONENTS = (CAMERA_IMAGE, CAMERA_CALIBRATION)


def range_image(component: Component, ret: int) -> tuple[str, str]:
    """The (values, shape) columns of return `ret` (1 or 2) of a range-image component."""
    return component.column(f"range_image_return{ret}.values"), component.column(f"range_image_return{ret}.shape")


VEHICLE_FROM_LIDAR = LIDAR_CALIBRATION.column("extrinsic.transform")
INCLINATION_MIN = LIDAR_CALIBRATION.column("beam_inclination.min")
INCLINATION_MAX = LIDAR_CALIBRATION.column("beam_inclination.max")
INCLINATION_VALUES = LIDAR_CALIBRATION.column("beam_inclination.values")
WORLD_FROM_VEHICLE = VEHICLE_POSE.column("world_from_vehicle.transform")

IMAGE = CAMERA_IMAGE.column("image")
CAMERA_POSE = CAMERA_IMAGE.column("pose.transform")
POSE_TIMESTAMP = CAMERA_IMAGE.column("pose_timestamp")

INTRINSICS = tuple(CAMERA_CALIBRATION.column(f"intrinsic.{k}") for k in ("f_u", "f_v", "c_u", "c_v"))
DISTORTION = tuple(CAMERA_CALIBRATION.column(f"intrinsic.{k}") for k in ("k1", "k2", "p1", "p2", "k3"))
VEHICLE_FROM_CAMERA = CAMERA_CALIBRATION.column("extrinsic.transform")
CAMERA_WIDTH = CAMERA_CALIBRATION.column("width")
CAMERA_HEIGHT = CAMERA_CALIBRATION.column("height")
SHUTTER_DIRECTION = CAMERA_CALIBRATION.column("rolling_shutter_direction")
