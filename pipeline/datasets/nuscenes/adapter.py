"""The nuScenes adapter: `NuScenesReader` records and the nuScenes file formats behind the protocol
of `superflow.pipeline.datasets.adapter` (the synthetic world is written in this format too)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.datasets.adapter import CameraTruth, LidarScan, SceneRecord
from superflow.pipeline.datasets.nuscenes.camera_truth import camera_gt_paths, gt_root, load_camera_labels
from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.nuscenes.io import read_image, read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader
from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, SweepFrame
from superflow.schemas.errors import ConfigError


_RECORD_CACHE = 256  # records kept per adapter: a few work units' worth


class NuScenesAdapter:
    """One nuScenes dataroot/version (`scenes` narrows it to those scene names, in any order)."""

    has_cameras = True

    def __init__(self, dataroot: Path | str, version: str, *, num_sweeps: int, scenes: tuple[str, ...] = ()) -> None:
        self.reader = NuScenesReader(dataroot, version, n_sweeps=num_sweeps)
        self._wanted = frozenset(scenes)
        unknown = sorted(self._wanted - {s.name for s in self.reader.scenes()})
        if unknown:
            known = ", ".join(s.name for s in self.reader.scenes()[:5])
            raise ConfigError(f"dataset.scenes names {unknown}, which {self.reader.dataroot}/{version} does not have "
                              f"(first known: {known})")
        self._truth = gt_root(self.reader.dataroot, version).is_dir()
        self._records: dict[str, KeyframeRecord] = {}

    @property
    def name(self) -> str:
        return f"nuscenes/{self.reader.version}"

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(self.reader.class_names[1:])  # entry 0 of the reader's names is "ignore"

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

    def camera_truth(self, camera: CameraFrame) -> CameraTruth:
        """The synthetic world's class and object-id maps of the camera (a real nuScenes has none)."""
        if not self._truth:
            raise DataFileError(f"{self.reader.dataroot} has no per-camera ground truth "
                                f"({gt_root(self.reader.dataroot, self.reader.version)} is missing): the synthetic_gt "
                                "backend runs on the synthetic world only; choose another superpixels.backend")
        raw, instance = load_camera_labels(self.reader.dataroot, self.reader.version, camera.sample_data_token)
        class_map = self.reader.labels16(raw.ravel()).reshape(raw.shape).astype(np.int16)
        return CameraTruth(class_map=class_map, instance=instance.astype(np.int32))

    def input_stamp(self, token: str) -> Any:
        """The sample's table rows and the (size, mtime_ns) of every file they name, plus the synthetic
        world's ground-truth maps of its cameras where the dataroot has them."""
        inputs = self.reader.inputs(token)
        root = self.reader.dataroot
        stats = inputs.stats(root)
        if self._truth:
            for key, row in inputs.rows.items():
                if key.startswith("sample_data/") and row is not None and row.get("fileformat") != "pcd":
                    stats.extend(file_stat(p, root) for p in camera_gt_paths(root, self.reader.version, row["token"]))
        return {"rows": inputs.rows, "files": stats}

    def dataset_stamp(self) -> Any:
        return {"categories": self.reader.categories}
