"""The Waymo Open Dataset v2 components as Arrow tables, in the exact column names and types of the v2
dataclasses (FORMATS.md section 2; the schemas generated from `v2/perception/*.py`), and their files.

`SCHEMAS` declares the eight components the synthetic writer produces; each `*_table` builds one
segment's table from plain numpy arrays; `write_component` writes `{split}/{tag}/{segment}.parquet`.
`quirks=True` writes two departures the repository's own test files have (a float32
`vehicle_pose` transform, a string `key.camera_name`), which readers must cast.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from superflow.schemas.atomic import atomic_path

SEG, TS, LASER, CAM = "key.segment_context_name", "key.frame_timestamp_micros", "key.laser_name", "key.camera_name"
CAMERA_NAMES = {1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT"}
_M16 = pa.list_(pa.float64(), 16)
_SHAPE = pa.list_(pa.int32(), 3)


def _range_image_fields(cls: str, returns: Sequence[int], item: pa.DataType) -> list[pa.Field]:
    out = []
    for ret in returns:
        out += [pa.field(f"[{cls}].range_image_return{ret}.values", pa.list_(item)),
                pa.field(f"[{cls}].range_image_return{ret}.shape", _SHAPE)]
    return out


def _schema(cls: str, keys: Sequence[tuple[str, pa.DataType]], fields: Sequence[tuple[str, pa.DataType]]) -> pa.Schema:
    return pa.schema([pa.field(k, t) for k, t in keys] + [pa.field(f"[{cls}].{n}", t) for n, t in fields])


_FRAME_LASER = ((SEG, pa.string()), (TS, pa.int64()), (LASER, pa.int8()))
SCHEMAS: dict[str, pa.Schema] = {
    "camera_calibration": _schema("CameraCalibrationComponent", ((SEG, pa.string()), (CAM, pa.int8())), (
        *((f"intrinsic.{k}", pa.float64()) for k in ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3")),
        ("extrinsic.transform", _M16), ("width", pa.int32()), ("height", pa.int32()),
        ("rolling_shutter_direction", pa.int8()))),
    "camera_image": _schema("CameraImageComponent", ((SEG, pa.string()), (TS, pa.int64()), (CAM, pa.int8())), (
        ("image", pa.binary()), ("pose.transform", _M16),
        *((f"velocity.linear_velocity.{a}", pa.float32()) for a in "xyz"),
        *((f"velocity.angular_velocity.{a}", pa.float64()) for a in "xyz"),
        ("pose_timestamp", pa.float64()), ("rolling_shutter_params.shutter", pa.float64()),
        ("rolling_shutter_params.camera_trigger_time", pa.float64()),
        ("rolling_shutter_params.camera_readout_done_time", pa.float64()))),
    "lidar_calibration": _schema("LiDARCalibrationComponent", ((SEG, pa.string()), (LASER, pa.int8())), (
        ("extrinsic.transform", _M16), ("beam_inclination.min", pa.float64()), ("beam_inclination.max", pa.float64()),
        ("beam_inclination.values", pa.list_(pa.float64())))),
    "lidar_camera_projection": pa.schema([pa.field(k, t) for k, t in _FRAME_LASER]
                                         + _range_image_fields("LiDARCameraProjectionComponent", (1, 2), pa.float32())),
    "lidar": pa.schema([pa.field(k, t) for k, t in _FRAME_LASER] + _range_image_fields("LiDARComponent", (1, 2), pa.float32())),
    "lidar_pose": pa.schema([pa.field(k, t) for k, t in _FRAME_LASER] + _range_image_fields("LiDARPoseComponent", (1,), pa.float32())),
    "lidar_segmentation": pa.schema([pa.field(k, t) for k, t in _FRAME_LASER]
                                    + _range_image_fields("LiDARSegmentationLabelComponent", (1, 2), pa.int32())),
    "vehicle_pose": _schema("VehiclePoseComponent", ((SEG, pa.string()), (TS, pa.int64())),
                            (("world_from_vehicle.transform", _M16),)),
}
_CLASS = {"lidar": "LiDARComponent", "lidar_pose": "LiDARPoseComponent", "lidar_segmentation": "LiDARSegmentationLabelComponent",
          "lidar_camera_projection": "LiDARCameraProjectionComponent"}


def _images(values: Sequence[np.ndarray], dtype: type) -> tuple[pa.Array, pa.Array]:
    """(values, shape) columns of range images (H, W, C), flattened row-major, channel innermost."""
    flat = pa.array([np.ascontiguousarray(v, dtype=dtype).reshape(-1) for v in values], type=pa.list_(pa.from_numpy_dtype(dtype)))
    return flat, pa.array([list(v.shape) for v in values], type=_SHAPE)


def _matrices(transforms: Sequence[np.ndarray], item: pa.DataType = pa.float64()) -> pa.Array:
    return pa.array([np.asarray(t, dtype=np.float64).reshape(16).tolist() for t in transforms], type=pa.list_(item, 16))


def range_image_table(tag: str, segment: str, rows: Sequence[tuple[int, int, Mapping[int, np.ndarray]]]) -> pa.Table:
    """A lidar / lidar_pose / lidar_segmentation / lidar_camera_projection table: rows of
    (timestamp, laser, {return: (H, W, C) image})."""
    schema, cls = SCHEMAS[tag], _CLASS[tag]
    dtype = np.int32 if tag == "lidar_segmentation" else np.float32
    columns: dict[str, pa.Array] = {SEG: pa.array([segment] * len(rows), pa.string()),
                                    TS: pa.array([r[0] for r in rows], pa.int64()), LASER: pa.array([r[1] for r in rows], pa.int8())}
    for ret in (1, 2) if tag != "lidar_pose" else (1,):
        values, shape = _images([r[2][ret] for r in rows], dtype)
        columns[f"[{cls}].range_image_return{ret}.values"], columns[f"[{cls}].range_image_return{ret}.shape"] = values, shape
    return pa.table(columns, schema=schema)


def vehicle_pose_table(segment: str, timestamps: Sequence[int], world_from_vehicle: Sequence[np.ndarray], *,
                       quirks: bool = False) -> pa.Table:
    """vehicle_pose: one row per frame (`quirks`: the transform stored as float32)."""
    schema = SCHEMAS["vehicle_pose"]
    if quirks:
        schema = schema.set(2, pa.field(schema.names[2], pa.list_(pa.float32(), 16)))
    return pa.table({SEG: pa.array([segment] * len(timestamps)), TS: pa.array(timestamps, pa.int64()),
                     schema.names[2]: _matrices(world_from_vehicle, schema.field(2).type.value_type)}, schema=schema)


def lidar_calibration_table(segment: str, lasers: Sequence[Mapping[str, object]]) -> pa.Table:
    """lidar_calibration: per laser {laser, extrinsic (4, 4), min, max, values (H,) or None}."""
    c = "[LiDARCalibrationComponent]."
    return pa.table({
        SEG: pa.array([segment] * len(lasers)), LASER: pa.array([l["laser"] for l in lasers], pa.int8()),
        c + "extrinsic.transform": _matrices([l["extrinsic"] for l in lasers]),
        c + "beam_inclination.min": pa.array([l["min"] for l in lasers], pa.float64()),
        c + "beam_inclination.max": pa.array([l["max"] for l in lasers], pa.float64()),
        c + "beam_inclination.values": pa.array([None if l["values"] is None else list(l["values"]) for l in lasers],
                                                pa.list_(pa.float64())),
    }, schema=SCHEMAS["lidar_calibration"])


def _camera_keys(cameras: Sequence[int], quirks: bool) -> pa.Array:
    return pa.array([CAMERA_NAMES[c] for c in cameras]) if quirks else pa.array(cameras, pa.int8())


def camera_calibration_table(segment: str, cameras: Sequence[Mapping[str, object]], *, quirks: bool = False) -> pa.Table:
    """camera_calibration: per camera {camera, f_u..k3, extrinsic (4, 4), width, height, shutter}."""
    c = "[CameraCalibrationComponent]."
    columns: dict[str, pa.Array] = {SEG: pa.array([segment] * len(cameras)),
                                    CAM: _camera_keys([int(x["camera"]) for x in cameras], quirks)}
    for key in ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3"):
        columns[c + f"intrinsic.{key}"] = pa.array([x[key] for x in cameras], pa.float64())
    columns[c + "extrinsic.transform"] = _matrices([x["extrinsic"] for x in cameras])
    columns[c + "width"] = pa.array([x["width"] for x in cameras], pa.int32())
    columns[c + "height"] = pa.array([x["height"] for x in cameras], pa.int32())
    columns[c + "rolling_shutter_direction"] = pa.array([x["shutter"] for x in cameras], pa.int8())
    schema = SCHEMAS["camera_calibration"]
    return pa.table(columns, schema=schema.set(1, pa.field(CAM, pa.string())) if quirks else schema)


def camera_image_table(segment: str, rows: Sequence[Mapping[str, object]], *, quirks: bool = False) -> pa.Table:
    """camera_image: per (frame, camera) {timestamp, camera, jpeg, pose (4, 4), pose_timestamp, trigger, readout,
    shutter, linear (3,), angular (3,)}."""
    c = "[CameraImageComponent]."
    columns: dict[str, pa.Array] = {
        SEG: pa.array([segment] * len(rows)), TS: pa.array([r["timestamp"] for r in rows], pa.int64()),
        CAM: _camera_keys([int(r["camera"]) for r in rows], quirks),
        c + "image": pa.array([r["jpeg"] for r in rows], pa.binary()), c + "pose.transform": _matrices([r["pose"] for r in rows]),
    }
    for i, axis in enumerate("xyz"):
        columns[c + f"velocity.linear_velocity.{axis}"] = pa.array([float(r["linear"][i]) for r in rows], pa.float32())
    for i, axis in enumerate("xyz"):
        columns[c + f"velocity.angular_velocity.{axis}"] = pa.array([float(r["angular"][i]) for r in rows], pa.float64())
    for name, key in (("pose_timestamp", "pose_timestamp"), ("rolling_shutter_params.shutter", "shutter"),
                      ("rolling_shutter_params.camera_trigger_time", "trigger"),
                      ("rolling_shutter_params.camera_readout_done_time", "readout")):
        columns[c + name] = pa.array([float(r[key]) for r in rows], pa.float64())
    schema = SCHEMAS["camera_image"]
    return pa.table(columns, schema=schema.set(2, pa.field(CAM, pa.string())) if quirks else schema)


def write_component(folder: Path, tag: str, segment: str, table: pa.Table, *, row_group_rows: int,
                    rng: np.random.Generator | None = None) -> Path:
    """Write `folder/tag/segment.parquet` atomically, rows shuffled by `rng` (the bucket's files are not
    sorted by key) in row groups of `row_group_rows`."""
    if rng is not None and table.num_rows > 1:
        table = table.take(pa.array(rng.permutation(table.num_rows)))
    path = folder / tag / f"{segment}.parquet"
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, row_group_size=max(1, row_group_rows), compression="zstd")
    return path
