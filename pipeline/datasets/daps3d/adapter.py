"""The DAPS-3D adapter: one DAPS set (DAPS-1 or DAPS-2) behind the protocol of
`superflow.pipeline.datasets.adapter`. Camera-free: the engine writes its scans layout.

Layout (DATASETS.md section 8, the official `parser.py`): DATAROOT is the official loader's root
(`Dataset/`, holding `daps-1/`; the loader's config spells it `daps1`, both are read) or the set's own
folder (the one holding `data/`):

    daps-1/data/NN/clouds/<number>.bin      float32 x, y, z, 4th value (Ouster "signal", UNVERIFIED; the
                                            official reader ignores it; stored here as the intensity)
    daps-1/data/NN/labels/<number>.label    int32 a point, SemanticKITTI raw ids; semantic = value & 0xFFFF
    (.npy clouds and labels are read too, as the official parser accepts them)

Note the trap: the point folder is `clouds/`, not SemanticKITTI's `velodyne/`. Which set Seal's
"DAPS-3D" is, is UNVERIFIED; `dataset.version` = `daps-1` (the default, the only one large enough for
Half/Full) or `daps-2` picks it. Split (`cfgs/navigation.yml`): DAPS-1 train 00-07, 09, 10 and valid 08;
DAPS-2's three sequences are all valid. No poses (`has_poses` False), no times: scan n is n * 0.1 s.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.base.records import CameraFrame
from superflow.pipeline.datasets.files import read_float_records
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.scan_folders import (
    ScanFiles,
    ScanFolderAdapter,
    ScanFolders,
    npy_labels,
    npy_points,
    numbered_files,
    select_scenes,
)
from superflow.pipeline.datasets.semantickitti.io import SEMANTIC_MASK, read_raw_labels
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

DATASET_NAME = "daps3d"
DEFAULT_LABEL_CONFIG = "daps3d"
RELEASES = ("daps-1", "daps-2")  # dataset.version; the first is the default
_FOLDERS = {"daps-1": ("daps-1", "daps1"), "daps-2": ("daps-2", "daps2")}
OUSTER_BEAMS = 64  # Ouster OS0, 64 x 1024
SCAN_PERIOD_US = 100_000  # nominal 10 Hz; DAPS ships no per-scan times
DAPS2_SEQUENCES = ("38-18_7_72_90", "42-48_10_78_90", "44-18_11_15_32")
SPLITS: dict[str, dict[str, tuple[str, ...]]] = {
    "daps-1": {"train": ("00", "01", "02", "03", "04", "05", "06", "07", "09", "10"), "valid": ("08",)},
    "daps-2": {"valid": DAPS2_SEQUENCES},
}
_CLOUD_SUFFIXES = (".bin", ".npy")
_LABEL_SUFFIXES = (".label", ".npy")


def set_folder(root: Path, release: str) -> Path:
    """The folder of `release` under `root` (`root/daps-1`, `root/daps1`, or `root` itself when it holds
    `data/`); MissingTableError naming the folders it looked for."""
    candidates = [root / name for name in _FOLDERS[release]]
    for folder in candidates:
        if (folder / "data").is_dir():
            return folder
    if (root / "data").is_dir():
        return root
    raise MissingTableError(f"{root} holds no DAPS-3D {release} folder: expected {candidates[0]}/data/NN/clouds/ "
                            f"(or {candidates[1].name}/, or DATAROOT being the set's folder holding data/)")


class Daps3dAdapter(ScanFolderAdapter):
    """The sequences of one DAPS set (those of `split`, or of `scenes`, if given).

    Raises:
        MissingTableError: no `data/NN/clouds/` folder, or a folder with two files of one scan number.
        ConfigError: an unknown release, split or label config, a scene the selection does not have, or
            DAPS-2's sequences read as DAPS-1.
    """

    title = "DAPS-3D"
    num_beams = OUSTER_BEAMS

    def __init__(self, dataroot: Path | str, *, release: str = RELEASES[0], split: str = "",
                 scenes: tuple[str, ...] = (), label_config: str = "") -> None:
        if release not in RELEASES:
            raise ConfigError(f"unknown DAPS-3D set {release!r}; known: {list(RELEASES)}")
        self.release = release
        config = resolve_label_config(label_config, folder=Path(__file__).parent, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        super().__init__(dataroot, config, max_raw=SEMANTIC_MASK)
        self.folder = set_folder(self.root, release)
        data = self.folder / "data"
        present = sorted(p.parent.name for p in data.glob("*/clouds") if p.is_dir())
        if not present:
            raise MissingTableError(f"{data} holds no sequence folder NN/clouds/ (DAPS keeps its points in clouds/, "
                                    "not velodyne/); extract the DAPS archive there")
        if release == "daps-1" and set(present) <= set(DAPS2_SEQUENCES):
            raise ConfigError(f"{data} holds DAPS-2's sequences {present}: pass dataset.version=daps-2")
        selected = select_scenes(present, split, scenes, SPLITS[release], dataset=f"DAPS-3D {release}",
                                 root=data)
        self.index = ScanFolders(f"{DATASET_NAME}/{release}", self.root,
                                 {seq: self._scans(data / seq) for seq in selected}, period_us=SCAN_PERIOD_US)

    def _scans(self, folder: Path) -> list[ScanFiles]:
        labels = numbered_files(folder / "labels", _LABEL_SUFFIXES) if (folder / "labels").is_dir() else None
        scans = []
        for number, path in numbered_files(folder / "clouds", _CLOUD_SUFFIXES).items():
            label = None if labels is None else labels.get(number, folder / "labels" / f"{path.stem}.label")
            scans.append(ScanFiles(folder.name, number, path, label))
        return scans

    def points(self, path: Path) -> np.ndarray:
        """A `.bin` of float32 x, y, z, signal, or a `.npy` of 3 or more float columns (DataFileError:
        missing, truncated or malformed)."""
        if path.suffix == ".npy":
            return npy_points(path, what="DAPS-3D cloud", min_columns=3)
        return read_float_records(path, 4, what="DAPS-3D cloud")

    def raw_labels(self, path: Path, n_points: int) -> np.ndarray:
        """The lower 16 bits of a `.label` int32 a point, or of a `.npy` integer array (DataFileError:
        missing, malformed, or another count)."""
        raw = (npy_labels(path, n_points, what="DAPS-3D label file") if path.suffix == ".npy"
               else read_raw_labels(path, n_points).astype(np.int64))
        return raw & SEMANTIC_MASK

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError("DAPS-3D has no cameras")

    def own_stamp(self) -> dict[str, Any]:
        return {"release": self.release}
