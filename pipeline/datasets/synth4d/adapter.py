"""The Synth4D adapter: one sensor set of Synth4D behind the protocol of `superflow.pipeline.datasets.adapter`.
Camera-free: the engine writes its scans layout.

Layout (DATASETS.md section 9, the GIPSO / LiDOG README trees and loaders; DATAROOT holds the sensor sets):

    kitti_synth/<Town>/velodyne/<id>.npy    float (N, >=4): x, y, z, intensity, ... (column count and
                                            dtype UNVERIFIED: the loaders read [:, :3] and [:, 3])
    kitti_synth/<Town>/labels/<id>.npy      integer CARLA semantic tag a point, no instance packing
    kitti_synth/<Town>/calib/<id>.npy       not read (its content is UNVERIFIED)
    nuscenes_synth/...                      the same for the HDL-32E set
    splits/kitti_synth/{training,validation}_split.pkl   GIPSO's split (`splits.py`)

The traps: `.npy`, not `.bin`, and file names that may be unpadded (`0.npy`, `123.npy`: the loaders build
`str(id) + '.npy'`, the README tree shows `000000.npy`); both are read, and scans sort by number.
`dataset.version` = `kitti_synth` (Synth4D-KITTI, HDL-64E: the default, UNVERIFIED which set Seal used)
or `nuscenes_synth` (HDL-32E) picks the set. `dataset.split` = `train` | `validation` (the pickles).
No poses (`has_poses` False), no times: frame n is stamped n * 0.1 s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import MissingTableError
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.scan_folders import (
    ScanFiles,
    ScanFolderAdapter,
    ScanFolders,
    npy_labels,
    npy_points,
    numbered_files,
)
from superflow.pipeline.datasets.synth4d.splits import SPLIT_FILES, read_split
from superflow.schemas.errors import ConfigError

DATASET_NAME = "synth4d"
DEFAULT_LABEL_CONFIG = "synth4d"
SENSOR_SETS = {"kitti_synth": 64, "nuscenes_synth": 32}  # dataset.version -> beams (HDL-64E, HDL-32E)
DEFAULT_SENSOR_SET = "kitti_synth"
SCAN_PERIOD_US = 100_000  # nominal; Synth4D ships no per-frame times


class Synth4dAdapter(ScanFolderAdapter):
    """The towns of one Synth4D sensor set: the frames of `split`'s pickle, or every frame; only the
    towns of `scenes`, if given.

    Raises:
        MissingTableError: no `<sensor>/<Town>/velodyne/` folder; a split pickle missing or malformed.
        ConfigError: an unknown sensor set, split or label config, or a town the selection does not have.
    """

    title = "Synth4D"
    has_poses = False  # calib/*.npy is of unknown content: records carry the identity

    def __init__(self, dataroot: Path | str, *, sensor_set: str = DEFAULT_SENSOR_SET, split: str = "",
                 scenes: tuple[str, ...] = (), label_config: str = "") -> None:
        if sensor_set not in SENSOR_SETS:
            raise ConfigError(f"unknown Synth4D sensor set {sensor_set!r}; known: {sorted(SENSOR_SETS)}")
        self.sensor_set = sensor_set
        self.num_beams = SENSOR_SETS[sensor_set]
        config = resolve_label_config(label_config, folder=Path(__file__).parent, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        super().__init__(dataroot, config, max_raw=max(config.learning_map))
        folder = self.root / sensor_set
        towns = sorted(p.parent.name for p in folder.glob("*/velodyne") if p.is_dir())
        if not towns:
            raise MissingTableError(f"{self.root} holds no Synth4D folder {sensor_set}/<Town>/velodyne/; pass the "
                                    f"folder holding {sensor_set}/ and splits/ (dataset.version picks the sensor set: "
                                    f"{', '.join(SENSOR_SETS)})")
        self.split_file = None
        wanted: dict[str, tuple[int, ...] | None] = {town: None for town in towns}  # None: every frame
        if split:
            if split not in SPLIT_FILES:
                raise ConfigError(f"unknown Synth4D split {split!r}; known: {sorted(SPLIT_FILES)}")
            self.split_file = self.root / "splits" / sensor_set / SPLIT_FILES[split]
            wanted = dict(read_split(self.split_file))  # a town not extracted fails frame by frame
        if scenes:
            unknown = sorted(set(scenes) - set(wanted))
            if unknown:
                raise ConfigError(f"dataset.scenes names towns {unknown}, which {folder} does not hold"
                                  f"{' in split ' + split if split else ''} (present: {sorted(wanted)})")
            wanted = {town: wanted[town] for town in scenes}
        self.index = ScanFolders(f"{DATASET_NAME}/{sensor_set}", self.root,
                                 {t: self._scans(folder / t, ids) for t, ids in wanted.items()}, period_us=SCAN_PERIOD_US)

    def _scans(self, folder: Path, ids: tuple[int, ...] | None) -> list[ScanFiles]:
        """The frames `ids` (all when None) of one town, padded or unpadded names alike."""
        found = numbered_files(folder / "velodyne", (".npy",)) if (folder / "velodyne").is_dir() else {}
        labels = folder / "labels"
        scans = []
        for number in (sorted(found) if ids is None else ids):
            points = found.get(number, folder / "velodyne" / f"{number}.npy")  # the loaders' unpadded name
            scans.append(ScanFiles(folder.name, number, points, labels / points.name if labels.is_dir() else None))
        return scans

    def points(self, path: Path) -> np.ndarray:
        """A `.npy` of 4 or more float columns (DataFileError: missing or malformed)."""
        return npy_points(path, what="Synth4D scan")

    def raw_labels(self, path: Path, n_points: int) -> np.ndarray:
        """A `.npy` of integer CARLA tags, no instance bits (DataFileError: missing, malformed, another count)."""
        return npy_labels(path, n_points, what="Synth4D label file")

    def scene_files(self, token: str) -> list[Path]:
        """The split pickle, where a split is read."""
        return [self.split_file] if self.split_file else []

    def own_stamp(self) -> dict[str, Any]:
        return {"sensor_set": self.sensor_set}
