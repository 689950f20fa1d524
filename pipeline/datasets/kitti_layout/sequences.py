"""A `sequences/` root laid out like SemanticKITTI's, indexed for one dataset: `SequenceReader`.

Layout: `ROOT/sequences/NN/{<points_dir>/XXXXXX.bin, <label folder>/XXXXXX.label, calib.txt, poses.txt,
times.txt}` (ROOT may also be the folder holding `dataset/sequences/`). What differs between the
datasets is data, a `SequenceLayout`: the name, the official split, the points folder, the float32
values a point, which label folder each sequence is read from, and whether calib/poses/times exist.

Poses (where `SequenceLayout.poses`): poses.txt holds cam0 poses cam0(0)_from_cam0(i); with Tr =
cam0_from_velo from calib.txt, the LiDAR pose of scan i in the LiDAR frame of scan 0 is
    global_from_lidar(i) = velo(0)_from_velo(i) = inv(Tr) @ P_i @ Tr      (the devkit's `parse_poses`),
so a sequence's "global" frame is the LiDAR frame of its first scan; sequences do not share one.
Without poses the records carry the identity (`has_poses` False: nothing may use it as a pose), and
without times.txt a scan's time is its index times `frame_period_s`.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import CalibrationError, DataFileError, DatasetError
from superflow.pipeline.datasets.files import read_float_records
from superflow.pipeline.datasets.kitti_layout.io import (
    SEMANTIC_MASK,
    check_rigid,
    lidar_poses,
    read_calibration,
    read_poses,
    read_raw_labels,
    read_times,
    semantic_ids,
)
from superflow.pipeline.datasets.label_config import learning_labels, learning_lut
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

SEQUENCE_NAME = re.compile(r"^\d{2}$")
FRAME_NAME = re.compile(r"^\d{6}$")


@dataclass(frozen=True)
class SequenceLayout:
    """How one KITTI-layout dataset names its files and what each sequence ships.

    Attributes:
        dataset: the name outputs store ("semantickitti", "scribblekitti", "semanticposs").
        title: how messages name the dataset ("SemanticKITTI").
        splits: official split name -> its sequences (two-digit names).
        points_dir: the folder of each sequence holding the point files.
        point_dims: float32 values a point (x, y, z, intensity first).
        labels_dir: the label folder of a sequence; `label_dirs` overrides it per sequence. A sequence
            without that folder has no labels (e.g. SemanticKITTI's test sequences).
        label_dirs: sequence -> its label folder where it differs (ScribbleKITTI: `scribbles` in train).
        poses: whether calib.txt's Tr and poses.txt give every scan's pose (False: neither is read).
        times: whether times.txt gives the scans' times (False: index * `frame_period_s`).
        frame_period_s: seconds between scans where there is no times.txt.
        root_hint: what to pass as the root, for the message when no sequences/ folder is found.
        points_hint: what to extract, for the message when a sequence has no points folder.
    """

    dataset: str
    title: str
    splits: Mapping[str, tuple[str, ...]]
    points_dir: str = "velodyne"
    point_dims: int = 4
    labels_dir: str = "labels"
    label_dirs: Mapping[str, str] = field(default_factory=dict)
    poses: bool = True
    times: bool = True
    frame_period_s: float = 0.1
    root_hint: str = "the folder the dataset's archives extract into"
    points_hint: str = "re-extract the point clouds"

    def label_dir(self, sequence: str) -> str:
        """The label folder sequence `sequence` is read from."""
        return self.label_dirs.get(sequence, self.labels_dir)


@dataclass(frozen=True)
class KittiScan:
    """One scan of a sequence, without loading any array.

    `label_path` is None where the sequence has no label folder (SemanticKITTI's test sequences 11-21).
    `global_from_lidar` (4, 4) float64 is velo(0)_from_velo(index): this scan's LiDAR frame into the
    LiDAR frame of the sequence's first scan (the identity for a dataset without poses). `timestamp_s`
    is seconds since the sequence start and `timestamp_us` the same in integer microseconds.
    `prev_token`/`next_token` are the adjacent scans of the sequence ("" at its ends).
    """

    dataset: str
    sequence: str
    index: int
    token: str
    velodyne_path: Path
    label_path: Path | None
    timestamp_s: float
    timestamp_us: int
    global_from_lidar: np.ndarray
    prev_token: str
    next_token: str


def scan_token(sequence: str, index: int) -> str:
    """The token of scan `index` of `sequence`: "08_000123"."""
    return f"{sequence}_{index:06d}"


def sequences_parent(root: Path, hint: str) -> Path:
    """`root` or `root/dataset`, whichever holds `sequences/`; DatasetError naming both otherwise."""
    for candidate in (root, root / "dataset"):
        if (candidate / "sequences").is_dir():
            return candidate
    raise DatasetError(f"{root} holds no sequences/ folder (nor dataset/sequences/); pass {hint}")


def frame_indices(folder: Path, suffix: str, hint: str) -> list[int]:
    """The sorted indices of the `XXXXXX<suffix>` files of `folder` (others are logged and ignored).

    Raises:
        DatasetError: `folder` is missing.
    """
    if not folder.is_dir():
        raise DatasetError(f"{folder} is missing; {hint}")
    indices = []
    for path in folder.iterdir():
        if path.suffix == suffix and FRAME_NAME.match(path.stem):
            indices.append(int(path.stem))
        else:
            logger.warning("ignoring %s: not a file named XXXXXX%s", path, suffix)
    return sorted(indices)


class SequenceReader:
    """Reads one KITTI-layout root into `KittiScan` records and labelled points.

    Args:
        root: the folder holding `sequences/`, or the folder holding `dataset/sequences/`.
        layout: the dataset's layout.
        learning_map: raw semantic id (lower 16 bits of a label word) -> learning class (0 = ignore).
        class_names: name of learning class i + 1.

    Raises:
        DatasetError: `root` holds no `sequences/` folder.
        ConfigError: the learning map reaches beyond the class names, or an entry is out of range.
    """

    def __init__(self, root: Path | str, layout: SequenceLayout, *, learning_map: Mapping[int, int],
                 class_names: Sequence[str]) -> None:
        self.layout = layout
        self.root = sequences_parent(Path(root).absolute(), layout.root_hint)
        self.learning_map = dict(learning_map)
        self._class_names = tuple(class_names)
        self._lut = learning_lut(self.learning_map, max_raw=SEMANTIC_MASK)
        top = max(self.learning_map.values(), default=0)
        if top > len(self._class_names):
            raise ConfigError(f"{layout.title}: learning_map reaches class {top} but only {len(self._class_names)} "
                              "class names were given")

    @property
    def dataset(self) -> str:
        """The dataset name stored in the outputs."""
        return self.layout.dataset

    @property
    def class_names(self) -> tuple[str, ...]:
        """Name of learning class i+1 (class 0 is ignore)."""
        return self._class_names

    def sequences(self, split: str | None = None) -> tuple[str, ...]:
        """The sequences present under `sequences/` (two-digit names), sorted; only those of the official
        `split` when one is given.

        Raises:
            ConfigError: an unknown split name.
        """
        present = tuple(sorted(p.name for p in (self.root / "sequences").iterdir()
                               if p.is_dir() and SEQUENCE_NAME.match(p.name)))
        if split is None:
            return present
        if split not in self.layout.splits:
            raise ConfigError(f"unknown {self.layout.title} split {split!r}; known: {sorted(self.layout.splits)}")
        return tuple(s for s in present if s in self.layout.splits[split])

    def sequence_dir(self, sequence: str | int) -> Path:
        """`sequences/NN`; DatasetError listing the present sequences when it is not a folder."""
        name = f"{sequence:02d}" if isinstance(sequence, int) else str(sequence)
        folder = self.root / "sequences" / name
        if not SEQUENCE_NAME.match(name) or not folder.is_dir():
            raise DatasetError(
                f"sequence {name!r} is not a folder of {self.root / 'sequences'}; present: {list(self.sequences())}"
            )
        return folder

    def calibration(self, sequence: str) -> dict[str, np.ndarray]:
        """calib.txt of `sequence`: "P0".."P3" and "Tr" (cam0_from_velo) as (4, 4) float64."""
        return read_calibration(self.sequence_dir(sequence) / "calib.txt")

    def scans(self, sequence: str) -> Iterator[KittiScan]:
        """The scans of `sequence` in index order; calib, poses and times are read once per call.

        Raises:
            DatasetError: the sequence or its points folder is missing.
            CalibrationError: calib.txt has no usable Tr, or poses.txt has fewer lines than scans.
            DataFileError: times.txt has fewer lines than scans, or a label file is missing.
        """
        layout = self.layout
        folder = self.sequence_dir(sequence)
        sequence = folder.name
        points = folder / layout.points_dir
        indices = frame_indices(points, ".bin", layout.points_hint)
        poses = self._poses(folder, indices)
        times = self._times(folder, indices)
        labels = folder / layout.label_dir(sequence)
        has_labels = labels.is_dir()
        for k, index in enumerate(indices):
            label_path = labels / f"{index:06d}.label" if has_labels else None
            if label_path is not None and not label_path.is_file():
                raise DataFileError(f"label file {label_path} is missing although {labels} exists; re-extract it")
            yield KittiScan(
                dataset=layout.dataset, sequence=sequence, index=index, token=scan_token(sequence, index),
                velodyne_path=points / f"{index:06d}.bin", label_path=label_path,
                timestamp_s=float(times[k]), timestamp_us=int(round(float(times[k]) * 1e6)),
                global_from_lidar=poses[k],
                prev_token=scan_token(sequence, indices[k - 1]) if k > 0 else "",
                next_token=scan_token(sequence, indices[k + 1]) if k + 1 < len(indices) else "",
            )

    def _poses(self, folder: Path, indices: list[int]) -> np.ndarray:
        """(S, 4, 4) float64 LiDAR poses of the scans `indices` (identities without poses)."""
        if not self.layout.poses:
            return np.broadcast_to(np.eye(4), (len(indices), 4, 4)).copy()
        cam0_from_velo = read_calibration(folder / "calib.txt")["Tr"]
        check_rigid(cam0_from_velo, folder / "calib.txt")
        poses_path = folder / "poses.txt"
        cam0_poses = read_poses(poses_path)
        if indices and len(cam0_poses) <= indices[-1]:
            raise CalibrationError(
                f"poses file {poses_path} has {len(cam0_poses)} poses but {folder / self.layout.points_dir} holds "
                f"scans up to {indices[-1]:06d}; use the poses.txt that belongs to this sequence"
            )
        return lidar_poses(cam0_poses[indices], cam0_from_velo)

    def _times(self, folder: Path, indices: list[int]) -> np.ndarray:
        """(S,) float64 seconds since the sequence start of the scans `indices`."""
        if not self.layout.times:
            return np.asarray(indices, dtype=np.float64) * self.layout.frame_period_s
        times_path = folder / "times.txt"
        times = read_times(times_path)
        if indices and len(times) <= indices[-1]:
            raise DataFileError(
                f"times file {times_path} has {len(times)} lines but {folder / self.layout.points_dir} holds scans "
                f"up to {indices[-1]:06d}; re-extract the sequence"
            )
        return times[indices]

    def read_scan(self, path: Path | str) -> np.ndarray:
        """(N, point_dims) float32 of a point file, x, y, z, intensity first.

        Raises:
            DataFileError: the file is missing, empty, not a multiple of the record size, or holds
                NaN/inf (`superflow.pipeline.datasets.files.read_float_records`).
        """
        return read_float_records(path, self.layout.point_dims, what=f"{self.layout.title} scan")

    def read_labels(self, path: Path | str, n_points: int) -> np.ndarray:
        """(n_points,) uint8 learning classes (0 = ignore) of a `.label` file: (l & 0xFFFF) through the map.

        Raises:
            DataFileError: wrong length, or a semantic id the learning map does not define.
        """
        return learning_labels(semantic_ids(read_raw_labels(path, n_points)), self._lut, where=path)
