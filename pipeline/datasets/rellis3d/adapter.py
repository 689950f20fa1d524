"""The RELLIS-3D adapter: the Ouster OS1-64 scans of `Rellis-3D/NNNNN/` behind the protocol of
`superflow.pipeline.datasets.adapter`. Camera-free: the engine writes its scans layout.

Layout (DATASETS.md section 4; DATAROOT is the `Rellis-3D/` folder):

    pt_train.lst pt_val.lst pt_test.lst                       the official split (a separate download)
    NNNNN/os1_cloud_node_kitti_bin/NNNNNN.bin                 float32 x, y, z, intensity
    NNNNN/os1_cloud_node_semantickitti_label_id/NNNNNN.label  uint32, semantic id = value & 0xFFFF
    NNNNN/poses.txt NNNNN/calib.txt                           poses (`index.py`)

An Ouster `.bin` is the organised 64 x 2048 grid, no-return cells included as all-zero points: point i
is ring i % 64 (ring 0 the first row) of column i // 64, and its intensity is the raw Ouster value / 65535
(about 0..0.01; stored as it is). `scan()` keeps the ring and drops the all-zero points with their
labels (a return cannot lie at the sensor's origin). The Velodyne VLP-32C folders are not read.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.base.records import KeyframeRecord, LidarScan
from superflow.pipeline.datasets.files import read_float_records
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.rellis3d.index import (
    LABELS_DIR,
    POINTS_DIR,
    SPLIT_FILES,
    pose_of,
    read_split_list,
    sequence_poses,
)
from superflow.pipeline.datasets.scan_folders import (
    ScanFiles,
    ScanFolderAdapter,
    ScanFolders,
    check_rigid,
    numbered_files,
)
from superflow.pipeline.datasets.semantickitti.io import SEMANTIC_MASK, read_raw_labels
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

DATASET_NAME = "rellis3d"
DEFAULT_LABEL_CONFIG = "rellis3d"
OUSTER_BEAMS = 64  # OS1-64: the organised grid's rows
SCAN_PERIOD_US = 100_000  # the OS1 spins at 10 Hz; RELLIS-3D ships no per-scan times


class Rellis3dAdapter(ScanFolderAdapter):
    """The sequences of one `Rellis-3D/` folder: the scans of the official `split`'s list, or every scan
    of every sequence; only those of `scenes`, if given.

    Raises:
        MissingTableError: the folder holds no sequence `NNNNN/os1_cloud_node_kitti_bin/`, or a split list
            is missing or malformed.
        ConfigError: an unknown split or label config, or a scene the selection does not have.
    """

    title = "RELLIS-3D"
    has_poses = True  # poses.txt: every scan's pose in its sequence's first LiDAR frame
    num_beams = OUSTER_BEAMS

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> None:
        config = resolve_label_config(label_config, folder=Path(__file__).parent, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        super().__init__(dataroot, config, max_raw=SEMANTIC_MASK)
        self.split_file = self._split_file(split)
        present = sorted(p.parent.name for p in self.root.glob(f"[0-9][0-9][0-9][0-9][0-9]/{POINTS_DIR}") if p.is_dir())
        if not present:
            raise MissingTableError(f"{self.root} holds no RELLIS-3D sequence folder NNNNN/{POINTS_DIR}/; pass the "
                                    "Rellis-3D folder (the one holding 00000/ .. 00004/ and pt_train.lst)")
        selected = self._selected(present, split)
        if scenes:
            unknown = sorted(set(scenes) - set(selected))
            if unknown:
                raise ConfigError(f"dataset.scenes names sequences {unknown}, which {self.root} does not hold"
                                  f"{' in split ' + split if split else ''} (present: {sorted(selected)})")
            selected = {s: selected[s] for s in scenes}
        self._poses: dict[str, np.ndarray] = {}
        self.index = ScanFolders(DATASET_NAME, self.root, selected, period_us=SCAN_PERIOD_US, pose=self._pose)

    def _split_file(self, split: str) -> Path | None:
        if not split:
            return None
        if split not in SPLIT_FILES:
            raise ConfigError(f"unknown RELLIS-3D split {split!r}; known: {sorted(SPLIT_FILES)} "
                              f"({', '.join(SPLIT_FILES.values())})")
        return self.root / SPLIT_FILES[split]

    def _selected(self, present: list[str], split: str) -> dict[str, list[ScanFiles]]:
        """sequence -> its scans: those of the split list, or every .bin of the sequence."""
        if self.split_file is None:
            return {seq: [self._files(seq, n) for n in numbered_files(self.root / seq / POINTS_DIR, (".bin",))]
                    for seq in present}
        selected: dict[str, list[ScanFiles]] = {}
        for seq, number in read_split_list(self.split_file):  # a sequence not extracted fails scan by scan
            selected.setdefault(seq, []).append(self._files(seq, number))
        if not selected:
            raise MissingTableError(f"split list {self.split_file} ({split}) lists no scan")
        return selected

    def _files(self, sequence: str, number: int) -> ScanFiles:
        folder = self.root / sequence
        labels = folder / LABELS_DIR
        return ScanFiles(sequence, number, folder / POINTS_DIR / f"{number:06d}.bin",
                         labels / f"{number:06d}.label" if labels.is_dir() else None)

    def _pose(self, scan: ScanFiles) -> np.ndarray:
        folder = self.root / scan.scene
        if scan.scene not in self._poses:
            self._poses[scan.scene] = sequence_poses(folder)  # errors are not cached: a repair is seen
        return check_rigid(pose_of(self._poses[scan.scene], scan.number, folder),
                           f"pose of scan {scan.number:06d} ({folder / 'poses.txt'} line {scan.number + 1})")

    def points(self, path: Path) -> np.ndarray:
        """A `.bin` of float32 x, y, z, intensity (DataFileError: missing or truncated)."""
        return read_float_records(path, 4, what="RELLIS-3D Ouster scan")

    def raw_labels(self, path: Path, n_points: int) -> np.ndarray:
        """The lower 16 bits of a `.label` word a point (DataFileError: missing, or another count)."""
        return read_raw_labels(path, n_points) & SEMANTIC_MASK

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """The returns of one organised scan: rings from the grid, all-zero points dropped; label 0 where
        the sequence has no label folder.

        Raises:
            DataFileError: a missing or truncated file, a point count that is not whole grid columns of
                64 rows, labels of another count, or a raw id outside the learning map.
        """
        points = self.points(record.lidar_path)
        n = points.shape[0]
        if n % OUSTER_BEAMS:
            raise DataFileError(f"RELLIS-3D Ouster scan {record.lidar_path} has {n} points, not whole columns of "
                                f"{OUSTER_BEAMS} rings (the organised 64 x 2048 grid); it is not an OS1-64 scan")
        label = self.labels(record, n)
        keep = np.any(points[:, :3] != 0.0, axis=1)
        ring = (np.arange(n) % OUSTER_BEAMS).astype(np.uint8)
        return LidarScan(xyz=np.ascontiguousarray(points[keep, :3]), intensity=np.ascontiguousarray(points[keep, 3]),
                         ring=ring[keep], label=label[keep])

    def scene_files(self, token: str) -> list[Path]:
        """The scan's sequence's poses.txt and calib.txt, and the split list where one is read."""
        folder = self.root / self.index.files(token).scene
        return [folder / "poses.txt", folder / "calib.txt", *([self.split_file] if self.split_file else [])]

    def own_stamp(self) -> dict[str, Any]:
        return {"drops": "all-zero points"}
