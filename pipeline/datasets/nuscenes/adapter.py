"""The nuScenes adapter: `NuScenesReader` records and the nuScenes file formats behind the protocol
of `superflow.pipeline.datasets.adapter`. Any dataroot in the nuScenes v1.0 layout reads through it;
a dataset that adds to the format (the synthetic world's annotation maps) subclasses it where it lives."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.datasets.nuscenes.io import read_image, read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.reader import CAMERA_ORDER, NuScenesReader
from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.schemas.errors import ConfigError


_RECORD_CACHE = 256  # records kept per adapter: a few work units' worth


class NuScenesAdapter:
    """One nuScenes dataroot/version (`scenes` narrows it to those scene names, in any order)."""

    has_cameras = True
    has_poses = True

    def __init__(self, dataroot: Path | str, version: str, *, num_sweeps: int, scenes: tuple[str, ...] = ()) -> None:
        self.reader = NuScenesReader(dataroot, version, n_sweeps=num_sweeps)
        self._wanted = frozenset(scenes)
        unknown = sorted(self._wanted - {s.name for s in self.reader.scenes()})
        if unknown:
            known = ", ".join(s.name for s in self.reader.scenes()[:5])
            raise ConfigError(f"dataset.scenes names {unknown}, which {self.reader.dataroot}/{version} does not have "
                              f"(first known: {known})")
        self._records: dict[str, KeyframeRecord] = {}

    @property
    def name(self) -> str:
        return f"nuscenes/{self.reader.version}"

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(self.reader.class_names[1:])  # entry 0 of the reader's names is "ignore"

    @property
    def camera_channels(self) -> tuple[str, ...]:
        """nuScenes' six cameras, clockwise from the front (the shards' camera order)."""
        return CAMERA_ORDER

    def scenes(self) -> tuple[SceneRecord, ...]:
        return tuple(SceneRecord(s.name, s.sample_tokens) for s in self.reader.scenes()
                     if not self._wanted or s.name in self._wanted)

    def record(self, token: str) -> KeyframeRecord:
        """The keyframe's record, built once per adapter (each stage of a unit asks for it again; the
        adapter itself is reopened when its tables change, `catalog.open_adapter`)."""
        if token not in self._records:
            if len(self._records) >= _RECORD_CACHE:
                self._records.pop(next(iter(self._records)))
            self._records[token] = self.reader.keyframe(token)
        return self._records[token]

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """Keyframe points; label 0 everywhere when the keyframe has no lidarseg record."""
        cloud = read_points(record.lidar_path)
        n = cloud.shape[0]
        if record.lidarseg_path is not None:
            label = self.reader.labels16(read_lidarseg(record.lidarseg_path, n))
        else:
            label = np.zeros(n, dtype=np.uint8)
        ring = cloud[:, 4]
        if np.any((ring < 0) | (ring > 255)):
            raise DataFileError(f"LiDAR file {record.lidar_path} holds ring indices outside 0..255; it is corrupt")
        return LidarScan(xyz=np.ascontiguousarray(cloud[:, :3]), intensity=np.ascontiguousarray(cloud[:, 3]),
                         ring=ring.astype(np.uint8), label=label.astype(np.uint8))

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        return read_points(sweep.path)

    def image(self, camera: CameraFrame) -> np.ndarray:
        return read_image(camera.image_path, width=camera.width, height=camera.height)

    def input_stamp(self, token: str) -> Any:
        """The sample's table rows and the (size, mtime_ns) of every file they name."""
        inputs = self.reader.inputs(token)
        return {"rows": inputs.rows, "files": inputs.stats(self.reader.dataroot)}

    def dataset_stamp(self) -> Any:
        return {"categories": self.reader.categories}
