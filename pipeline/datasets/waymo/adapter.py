"""The Waymo Open Dataset v2 adapter: Parquet components read with pyarrow, no TensorFlow, no Waymo package.

Samples are frames (10 Hz), tokens `<segment>/<frame_timestamp_micros>`, scenes the segments. Points are
in the frame's vehicle frame (`range_image.py`: the official conversion, TOP's per-pixel poses
included), which is what records call "the LiDAR frame", and `global_from_lidar` is the frame's
`vehicle_pose` (world <- vehicle): real poses, so `has_poses`. Sweeps are the previous frames, brought
over with the vehicle poses. Cameras are the five `camera_image` cameras with the global-shutter
approximation (`camera.py`). Labels are the 22 classes of `waymo.yaml` (TYPE_UNDEFINED ignored);
about one frame in five is labelled (`has_labels`): the scans layout takes only those.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingRecordError
from superflow.pipeline.base.geometry import invert_transform
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.waymo import columns as col
from superflow.pipeline.datasets.waymo.camera import cam_from_frame
from superflow.pipeline.datasets.waymo.options import WaymoOptions
from superflow.pipeline.datasets.waymo.points import FramePoints, frame_points
from superflow.pipeline.datasets.waymo.reader import SegmentReader
from superflow.pipeline.datasets.waymo.segments import Segment, find_segments, has_cameras

logger = logging.getLogger(__name__)

DATASET_NAME = "waymo"
LABEL_CONFIG = "waymo"
CAMERA_CHANNELS = tuple(col.CAMERA_NAMES[i] for i in sorted(col.CAMERA_NAMES))  # FRONT, FRONT_LEFT, ... SIDE_RIGHT
PROJECTION = "global_shutter"
_READERS = 4  # segments whose small tables and key indexes are kept
_RECORDS = 256
_POINTS = 8  # frames whose points are kept (project, sweeps and write read the same frame)


class WaymoAdapter:
    """The segments of one Waymo v2 download (`segments.split_folders` says which folders are read).

    Args:
        dataroot: a split folder (holding `lidar/`, `vehicle_pose/`, ...) or the folder above the
            bucket's `training/`, `validation/`, `testing/`.
        split: one of those split names, or "" (the dataroot's own split, or all of them).
        num_sweeps: previous frames each record lists as sweeps.
        scenes: only these segments.
        label_config: `dataset.label_config` ("" = waymo.yaml).
        options: `dataset.waymo` (returns, LiDARs).
    """

    has_poses = True

    def __init__(self, dataroot: Path | str, *, split: str = "", num_sweeps: int = 0, scenes: tuple[str, ...] = (),
                 label_config: str = "", options: WaymoOptions = WaymoOptions()) -> None:
        self.root = Path(dataroot).absolute()
        self.split, self.num_sweeps, self.options = split, int(num_sweeps), options
        self.labels = resolve_label_config(label_config, folder=Path(__file__).parent, default=LABEL_CONFIG,
                                           dataset=DATASET_NAME)
        self._lut = self.labels.lut(max_raw=int(max(self.labels.learning_map)))
        self._segments = {s.name: s for s in find_segments(self.root, split, tuple(scenes))}
        self._cameras = has_cameras(self.root, split)
        self._readers: OrderedDict[str, tuple[Any, SegmentReader]] = OrderedDict()
        self._records: OrderedDict[str, KeyframeRecord] = OrderedDict()
        self._points: OrderedDict[str, tuple[Any, FramePoints]] = OrderedDict()

    @property
    def name(self) -> str:
        return f"{DATASET_NAME}/{self.split}" if self.split else DATASET_NAME

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.labels.class_names

    @property
    def has_cameras(self) -> bool:
        return self._cameras

    @property
    def camera_channels(self) -> tuple[str, ...]:
        """The cameras of every record, in CameraName order (FRONT = 1 .. SIDE_RIGHT = 5)."""
        return CAMERA_CHANNELS if self._cameras else ()

    def scenes(self) -> tuple[SceneRecord, ...]:
        return tuple(SceneRecord(s.name, tuple(f"{s.name}/{t}" for t in s.timestamps.tolist()))
                     for s in self._segments.values())

    def has_labels(self, token: str) -> bool:
        """Whether the frame has TOP labels (a `lidar_segmentation` row)."""
        segment, timestamp, _ = self._where(token)
        return timestamp in segment.labelled

    def _where(self, token: str) -> tuple[Segment, int, int]:
        name, _, stamp = token.rpartition("/")
        segment = self._segments.get(name)
        if segment is None or not stamp.isdigit():
            raise MissingRecordError(f"frame {token!r} is not in {self.root} (tokens are <segment>/<timestamp_us>)")
        index = int(np.searchsorted(segment.timestamps, int(stamp)))
        if index >= segment.timestamps.size or int(segment.timestamps[index]) != int(stamp):
            raise MissingRecordError(f"segment {name} has no frame at {stamp} us ({segment.path(col.VEHICLE_POSE)})")
        return segment, int(stamp), index

    def _components(self) -> tuple[col.Component, ...]:
        return (*col.LIDAR_COMPONENTS, col.LIDAR_SEGMENTATION, *(col.CAMERA_COMPONENTS if self._cameras else ()))

    def _signature(self, segment: Segment) -> tuple[Any, ...]:
        return tuple(file_stat(segment.path(c), self.root) for c in self._components())

    def reader(self, segment: Segment) -> SegmentReader:
        """The segment's reader, kept while its files are unchanged."""
        signature = self._signature(segment)
        kept = self._readers.get(segment.name)
        if kept is None or kept[0] != signature:
            kept = (signature, SegmentReader(segment))
            self._readers[segment.name] = kept
        self._readers.move_to_end(segment.name)
        while len(self._readers) > _READERS:
            self._readers.popitem(last=False)
        return kept[1]

    def record(self, token: str) -> KeyframeRecord:
        if token not in self._records:
            self._records[token] = self._record(token)
            while len(self._records) > _RECORDS:
                self._records.popitem(last=False)
        return self._records[token]

    def _record(self, token: str) -> KeyframeRecord:
        segment, timestamp, i = self._where(token)
        reader = self.reader(segment)
        world_from_vehicle = reader.world_from_vehicle(timestamp)
        times = segment.timestamps.tolist()
        cameras = tuple(self._camera(reader, timestamp, c, world_from_vehicle) for c in sorted(col.CAMERA_NAMES)) \
            if self._cameras else ()
        sweeps = tuple(self._sweep(reader, timestamp, times[j], world_from_vehicle)
                       for j in range(i - 1, max(i - 1 - self.num_sweeps, -1), -1))
        name = segment.name
        return KeyframeRecord(
            dataset=self.name, scene_token=name, scene_name=name, sample_token=token, lidar_token=token,
            timestamp_us=timestamp, lidar_path=segment.path(col.LIDAR),
            lidarseg_path=segment.path(col.LIDAR_SEGMENTATION) if timestamp in segment.labelled else None,
            global_from_lidar=world_from_vehicle, cameras=cameras, sweeps=sweeps,
            prev_sample_token=f"{name}/{times[i - 1]}" if i > 0 else "",
            next_sample_token=f"{name}/{times[i + 1]}" if i + 1 < len(times) else "",
            prev_timestamp_us=times[i - 1] if i > 0 else 0, next_timestamp_us=times[i + 1] if i + 1 < len(times) else 0)

    def _camera(self, reader: SegmentReader, timestamp: int, camera: int, world_from_vehicle: np.ndarray) -> CameraFrame:
        calibration = reader.camera(camera)
        pose = reader.camera_pose(timestamp, camera)
        return CameraFrame(
            channel=col.CAMERA_NAMES[camera], sample_data_token=f"{reader.segment.name}/{timestamp}/{camera}",
            image_path=reader.segment.path(col.CAMERA_IMAGE), width=calibration.width, height=calibration.height,
            timestamp_us=pose.timestamp_us, intrinsics=calibration.intrinsics,
            cam_from_lidar=cam_from_frame(calibration, pose.world_from_vehicle, world_from_vehicle),
            distortion=calibration.distortion)

    def _sweep(self, reader: SegmentReader, timestamp: int, earlier: int, world_from_vehicle: np.ndarray) -> SweepFrame:
        lidar_from_sweep = invert_transform(world_from_vehicle) @ reader.world_from_vehicle(earlier)
        return SweepFrame(sample_data_token=f"{reader.segment.name}/{earlier}", path=reader.segment.path(col.LIDAR),
                          timestamp_us=earlier, time_lag_s=(timestamp - earlier) * 1e-6, lidar_from_sweep=lidar_from_sweep)

    def points(self, token: str) -> FramePoints:
        """The frame's points with every channel (`points.FramePoints`), kept for the next few reads."""
        segment, timestamp, _ = self._where(token)
        signature = self._signature(segment)
        kept = self._points.get(token)
        if kept is None or kept[0] != signature:
            cloud = frame_points(self.reader(segment), timestamp, self.options, labelled=timestamp in segment.labelled,
                                 lut=self._lut)
            if len(cloud) == 0:
                raise DataFileError(f"frame {timestamp} of segment {segment.name} ({segment.path(col.LIDAR)}) has no "
                                    "point with a positive range in the selected returns")
            kept = (signature, cloud)
            self._points[token] = kept
        self._points.move_to_end(token)
        while len(self._points) > _POINTS:
            self._points.popitem(last=False)
        return kept[1]

    def scan(self, record: KeyframeRecord) -> LidarScan:
        cloud = self.points(record.sample_token)
        return LidarScan(xyz=cloud.xyz, intensity=cloud.intensity, ring=cloud.ring, label=cloud.label)

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        cloud = self.points(sweep.sample_data_token)
        return np.column_stack([cloud.xyz, cloud.intensity, cloud.ring.astype(np.float32)]).astype(np.float32)

    def image(self, camera: CameraFrame) -> np.ndarray:
        name, stamp, number = camera.sample_data_token.rsplit("/", 2)
        segment, timestamp, _ = self._where(f"{name}/{stamp}")
        reader = self.reader(segment)
        data = reader.jpeg(timestamp, int(number))
        where = f"camera {camera.channel} of {reader.where(col.CAMERA_IMAGE, timestamp)}"
        if data[:2] == b"\xff\xd8" and not data.rstrip(b"\x00").endswith(b"\xff\xd9"):
            raise DataFileError(f"{where}: the JPEG has no end-of-image marker; it is truncated")
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise DataFileError(f"{where}: the image cannot be decoded")
        if image.shape[:2] != (camera.height, camera.width):
            raise DataFileError(f"{where}: the image is {image.shape[1]}x{image.shape[0]}, camera_calibration says "
                                f"{camera.width}x{camera.height}")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def input_stamp(self, token: str) -> Any:
        """The frame's token and the (size, mtime_ns) of every component file of its segment."""
        segment, _, _ = self._where(token)
        return {"token": token, "files": [list(s) for s in self._signature(segment)]}

    def dataset_stamp(self) -> Any:
        return {"labels": self.labels.name, "learning_map": sorted(self.labels.learning_map.items()),
                "classes": list(self.labels.class_names), "returns": list(self.options.returns),
                "lidars": list(self.options.lidars), "projection": PROJECTION}
