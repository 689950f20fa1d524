"""The SynLiDAR adapter: the sequences of a SynLiDAR root behind the protocol of
`superflow.pipeline.datasets.adapter`. Camera-free: the engine writes its scans layout.

Layout (DATASETS.md section 7; the FullDataset and the SubDataset alike; DATAROOT holds the sequences,
e.g. `SynLiDAR/` or PointDR's `SubSet/sequences/`):

    NN/velodyne/NNNNNN.bin    float32 x, y, z, intensity (range UNVERIFIED; stored as it is)
    NN/labels/NNNNNN.label    32 bits a point; semantic id = value & 0xFFFF (PointDR's reading: whether
                              the upper bits carry instances is UNVERIFIED, so they are masked off)

Learning map: `dataset.label_config` = `synlidar-19` (default, the authors' SemanticKITTI-compatible
19 classes), `synlidar-cosmix` (the same, pick-up and crowd ignored) or `synlidar-7` (GIPSO's 7).
Split: SynLiDAR has no official one; `dataset.split` = `train` | `validation` is GIPSO's full-set split.
No poses are documented (`has_poses` False) and no per-scan times: scan n is stamped n * 0.1 s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.base.records import CameraFrame
from superflow.pipeline.datasets.files import read_float_records
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.scan_folders import (
    ScanFiles,
    ScanFolderAdapter,
    ScanFolders,
    numbered_files,
    select_scenes,
)
from superflow.pipeline.datasets.semantickitti.io import SEMANTIC_MASK, read_raw_labels

DATASET_NAME = "synlidar"
DEFAULT_LABEL_CONFIG = "synlidar-19"
SIMULATED_BEAMS = 64  # a simulated HDL-64E-like LiDAR (UNVERIFIED)
SCAN_PERIOD_US = 100_000  # nominal; SynLiDAR ships no per-scan times
# GIPSO's full-set split (utils/dataset.py, version 'full'); SynLiDAR itself publishes none.
SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("01", "02", "03", "05", "06", "08", "09", "10", "11", "12"),
    "validation": ("00", "04", "07"),
}


class SynLidarAdapter(ScanFolderAdapter):
    """Every sequence `NN/` of a SynLiDAR root (those of `split`, or of `scenes`, if given).

    Raises:
        MissingTableError: the folder holds no `NN/velodyne/`.
        ConfigError: an unknown split or label config, or a scene the selection does not have.
    """

    title = "SynLiDAR"
    num_beams = SIMULATED_BEAMS

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> None:
        config = resolve_label_config(label_config, folder=Path(__file__).parent, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        super().__init__(dataroot, config, max_raw=SEMANTIC_MASK)
        present = sorted(p.parent.name for p in self.root.glob("[0-9][0-9]/velodyne") if p.is_dir())
        if not present:
            raise MissingTableError(f"{self.root} holds no SynLiDAR sequence folder NN/velodyne/; pass the folder "
                                    "holding 00/ .. 12/ (SynLiDAR/, or PointDR's SubSet/sequences/)")
        selected = select_scenes(present, split, scenes, SPLITS, dataset="SynLiDAR", root=self.root,
                                 note=" (GIPSO's full-set split; SynLiDAR publishes none)")
        self.index = ScanFolders(DATASET_NAME, self.root, {seq: self._scans(seq) for seq in selected},
                                 period_us=SCAN_PERIOD_US)

    def _scans(self, sequence: str) -> list[ScanFiles]:
        folder = self.root / sequence
        labels = folder / "labels"
        return [ScanFiles(sequence, n, path, labels / f"{n:06d}.label" if labels.is_dir() else None)
                for n, path in numbered_files(folder / "velodyne", (".bin",)).items()]

    def points(self, path: Path) -> np.ndarray:
        """A `.bin` of float32 x, y, z, intensity (DataFileError: missing or truncated)."""
        return read_float_records(path, 4, what="SynLiDAR scan")

    def raw_labels(self, path: Path, n_points: int) -> np.ndarray:
        """The lower 16 bits of a `.label` word a point (DataFileError: missing, or another count)."""
        return read_raw_labels(path, n_points) & SEMANTIC_MASK

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError("SynLiDAR has no cameras")
