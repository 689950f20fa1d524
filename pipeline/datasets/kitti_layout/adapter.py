"""The adapter the KITTI-layout datasets share: `SequenceAdapter` over a `SequenceReader`.

Scenes are the sequences (those of the official `split`, or of `scenes`, if given), samples their
scans in index order, tokens "NN_XXXXXX". Camera-free: the engine writes its scans layout. A dataset's
adapter subclasses it for what it alone has (SemanticPOSS: the `.tag` file that gives each point its
beam); `input_stamp` lists every file the record and the loaders read (`scan_files`, `sequence_files`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingRecordError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.kitti_layout.sequences import KittiScan, SequenceReader
from superflow.schemas.errors import ConfigError


def select_sequences(reader: SequenceReader, split: str, scenes: tuple[str, ...]) -> tuple[str, ...]:
    """The sequences of `split` ("" : all present) narrowed to `scenes` (empty: all of them).

    Raises:
        ConfigError: an unknown split, or a scene the root (or the split) does not hold.
    """
    sequences = reader.sequences(split or None)
    if scenes:
        unknown = sorted(set(scenes) - set(sequences))
        if unknown:
            raise ConfigError(f"dataset.scenes names sequences {unknown}, which {reader.root / 'sequences'} "
                              f"does not hold{' in split ' + split if split else ''} (present: {list(sequences)})")
        sequences = tuple(s for s in sequences if s in set(scenes))
    return sequences


class SequenceAdapter:
    """The sequences of one KITTI-layout root (see the module docstring)."""

    has_cameras = False

    def __init__(self, reader: SequenceReader, *, split: str = "", scenes: tuple[str, ...] = ()) -> None:
        self.reader = reader
        self._scans: dict[str, KittiScan] = {}
        self._scenes: list[SceneRecord] = []
        for sequence in select_sequences(reader, split, scenes):
            scans = list(self.reader.scans(sequence))
            self._scans.update((s.token, s) for s in scans)
            self._scenes.append(SceneRecord(sequence, tuple(s.token for s in scans)))

    @property
    def name(self) -> str:
        return self.reader.dataset

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.reader.class_names

    @property
    def has_poses(self) -> bool:
        """True where calib.txt and poses.txt give each scan's pose (`SequenceLayout.poses`)."""
        return self.reader.layout.poses

    def scenes(self) -> tuple[SceneRecord, ...]:
        return tuple(self._scenes)

    def kitti_scan(self, token: str) -> KittiScan:
        """The indexed scan of `token`; MissingRecordError for a token the root does not hold."""
        if token not in self._scans:
            raise MissingRecordError(f"scan {token!r} is not in {self.reader.root / 'sequences'}")
        return self._scans[token]

    def record(self, token: str) -> KeyframeRecord:
        s = self.kitti_scan(token)
        prev_t = self._scans[s.prev_token].timestamp_us if s.prev_token in self._scans else 0
        next_t = self._scans[s.next_token].timestamp_us if s.next_token in self._scans else 0
        return KeyframeRecord(
            dataset=s.dataset, scene_token=s.sequence, scene_name=s.sequence, sample_token=s.token, lidar_token=s.token,
            timestamp_us=s.timestamp_us, lidar_path=s.velodyne_path, lidarseg_path=s.label_path,
            global_from_lidar=s.global_from_lidar, cameras=(), sweeps=(), prev_sample_token=s.prev_token,
            next_sample_token=s.next_token, prev_timestamp_us=prev_t, next_timestamp_us=next_t,
        )

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """Points and learning labels (0 where the sequence has no labels); ring from `ring`."""
        points = self.reader.read_scan(record.lidar_path)
        n = points.shape[0]
        label = (np.zeros(n, dtype=np.uint8) if record.lidarseg_path is None
                 else self.reader.read_labels(record.lidarseg_path, n))
        return LidarScan(xyz=np.ascontiguousarray(points[:, :3]), intensity=np.ascontiguousarray(points[:, 3]),
                         ring=self.ring(record, points), label=label)

    def ring(self, record: KeyframeRecord, points: np.ndarray) -> np.ndarray:
        """(N,) uint8 beam index of each point: 0 here, a KITTI `.bin` carries none."""
        return np.zeros(points.shape[0], dtype=np.uint8)

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        raise DataFileError(f"{self.reader.layout.title} records carry no sweeps")

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError(f"the {self.reader.layout.title} adapter reads no camera images")

    def scan_files(self, s: KittiScan) -> list[Path]:
        """The files of one scan its loaders read: the points and (where the sequence has them) labels."""
        return [s.velodyne_path, *([s.label_path] if s.label_path is not None else [])]

    def sequence_files(self) -> tuple[str, ...]:
        """The per-sequence files every record of the sequence is built from."""
        layout = self.reader.layout
        return (("calib.txt", "poses.txt") if layout.poses else ()) + (("times.txt",) if layout.times else ())

    def input_stamp(self, token: str) -> Any:
        """The scan's files and its sequence's calib, poses and times where read (size, mtime_ns)."""
        s = self.kitti_scan(token)
        folder = s.velodyne_path.parent.parent
        files = self.scan_files(s) + [folder / name for name in self.sequence_files()]
        return {"files": [file_stat(p, self.reader.root) for p in files], "index": s.index}

    def dataset_stamp(self) -> Any:
        return {"learning_map": sorted(self.reader.learning_map.items()), "classes": list(self.reader.class_names)}
