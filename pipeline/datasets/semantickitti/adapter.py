"""The SemanticKITTI adapter: `SemanticKittiReader` scans behind the protocol of
`superflow.pipeline.datasets.adapter`. Camera-free: the engine writes its scans layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.semantickitti.constants import LEARNING_MAP
from superflow.pipeline.datasets.semantickitti.reader import KittiScan, SemanticKittiReader
from superflow.pipeline.base.errors import DataFileError, MissingRecordError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.schemas.errors import ConfigError

_SEQUENCE_FILES = ("calib.txt", "poses.txt", "times.txt")


class SemanticKittiAdapter:
    """The sequences of one SemanticKITTI root (those of the official `split`, or of `scenes`, if given)."""

    has_cameras = False
    has_poses = True

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = ()) -> None:
        self.reader = SemanticKittiReader(dataroot)
        sequences = self.reader.sequences(split or None)
        if scenes:
            unknown = sorted(set(scenes) - set(sequences))
            if unknown:
                raise ConfigError(f"dataset.scenes names sequences {unknown}, which {self.reader.root / 'sequences'} "
                                  f"does not hold{' in split ' + split if split else ''} (present: {list(sequences)})")
            sequences = tuple(s for s in sequences if s in set(scenes))
        self._scans: dict[str, KittiScan] = {}
        self._scenes = []
        for sequence in sequences:
            scans = list(self.reader.scans(sequence))
            self._scans.update((s.token, s) for s in scans)
            self._scenes.append(SceneRecord(sequence, tuple(s.token for s in scans)))

    @property
    def name(self) -> str:
        return self.reader.dataset

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.reader.class_names

    def scenes(self) -> tuple[SceneRecord, ...]:
        return tuple(self._scenes)

    def _scan(self, token: str) -> KittiScan:
        if token not in self._scans:
            raise MissingRecordError(f"scan {token!r} is not in {self.reader.root / 'sequences'}")
        return self._scans[token]

    def record(self, token: str) -> KeyframeRecord:
        s = self._scan(token)
        prev_t = self._scans[s.prev_token].timestamp_us if s.prev_token in self._scans else 0
        next_t = self._scans[s.next_token].timestamp_us if s.next_token in self._scans else 0
        return KeyframeRecord(
            dataset=s.dataset, scene_token=s.sequence, scene_name=s.sequence, sample_token=s.token, lidar_token=s.token,
            timestamp_us=s.timestamp_us, lidar_path=s.velodyne_path, lidarseg_path=s.label_path,
            global_from_lidar=s.global_from_lidar, cameras=(), sweeps=(), prev_sample_token=s.prev_token,
            next_sample_token=s.next_token, prev_timestamp_us=prev_t, next_timestamp_us=next_t,
        )

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """Ring 0 (a velodyne .bin carries no beam index); label 0 where the sequence has no labels."""
        points = self.reader.read_scan(record.lidar_path)
        n = points.shape[0]
        label = (np.zeros(n, dtype=np.uint8) if record.lidarseg_path is None
                 else self.reader.read_labels(record.lidarseg_path, n))
        return LidarScan(xyz=np.ascontiguousarray(points[:, :3]), intensity=np.ascontiguousarray(points[:, 3]),
                         ring=np.zeros(n, dtype=np.uint8), label=label)

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        raise DataFileError("SemanticKITTI records carry no sweeps")

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError("the SemanticKITTI adapter reads no camera images")

    def input_stamp(self, token: str) -> Any:
        """The scan's velodyne and label files and its sequence's calib, poses and times (size, mtime_ns)."""
        s = self._scan(token)
        root = self.reader.root
        folder = s.velodyne_path.parent.parent
        files = [s.velodyne_path, *( [s.label_path] if s.label_path is not None else [])]
        files += [folder / name for name in _SEQUENCE_FILES]
        return {"files": [file_stat(p, root) for p in files], "index": s.index}

    def dataset_stamp(self) -> Any:
        return {"learning_map": sorted(LEARNING_MAP.items()), "classes": list(self.reader.class_names)}
