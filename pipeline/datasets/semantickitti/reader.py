"""The SemanticKITTI adapter: `dataset/sequences/NN/` in, `KittiScan` records out, without the devkit.

Layout (FORMATS.md section 1): `sequences/NN/{velodyne/XXXXXX.bin, labels/XXXXXX.label, calib.txt,
poses.txt, times.txt}`; `labels/` exists only for 00-10.

Poses: poses.txt holds cam0 poses, cam0(0)_from_cam0(i). With Tr = cam0_from_velo from calib.txt, the
LiDAR pose of scan i in the LiDAR frame of scan 0 is (the devkit's `parse_poses`)
    global_from_lidar(i) = velo(0)_from_velo(i) = inv(Tr) @ P_i @ Tr,
so inv(global_from_lidar(j)) @ global_from_lidar(i) maps scan i into scan j. The "global" frame of a
sequence is therefore the LiDAR frame of its first scan; sequences do not share one.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.datasets.semantickitti.constants import (
    CLASS_NAMES,
    DATASET_NAME,
    LEARNING_MAP,
    SPLITS,
)
from superflow.pipeline.datasets.label_config import learning_labels, learning_lut
from superflow.pipeline.datasets.semantickitti.io import (
    SEMANTIC_MASK,
    read_calibration,
    read_poses,
    read_raw_labels,
    read_scan,
    read_times,
)
from superflow.pipeline.base.errors import CalibrationError, DataFileError, DatasetError
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

_SEQUENCE = re.compile(r"^\d{2}$")
_SCAN = re.compile(r"^\d{6}$")
RIGID_TOLERANCE = 1e-4  # Tr's rotation block is a calibrated estimate, orthonormal to ~1e-6, not exactly


@dataclass(frozen=True)
class KittiScan:
    """One scan of a sequence, without loading any array.

    `label_path` is None where the sequence has no label folder (the test sequences 11-21).
    `global_from_lidar` (4, 4) float64 is velo(0)_from_velo(index): this scan's LiDAR frame into the
    LiDAR frame of the sequence's first scan. `timestamp_s` is times.txt (seconds since the sequence
    start) and `timestamp_us` the same in integer microseconds. `prev_token`/`next_token` are the
    adjacent scans of the sequence ("" at its ends).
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


def lidar_poses(cam0_poses: np.ndarray, cam0_from_velo: np.ndarray) -> np.ndarray:
    """LiDAR poses from cam0 poses: (P, 4, 4) float64 inv(Tr) @ P_i @ Tr for (P, 4, 4) poses and (4, 4) Tr."""
    velo_from_cam0 = np.linalg.inv(cam0_from_velo)  # the devkit's inverse; Tr need not be exactly rigid
    return velo_from_cam0[None] @ cam0_poses @ cam0_from_velo[None]


class SemanticKittiReader:
    """Reads one SemanticKITTI root into `KittiScan` records and labelled points.

    Args:
        root: the folder holding `sequences/` (the archives' `dataset/`), or the folder holding `dataset/`.
        learning_map: raw semantic id -> learning class (default: the yaml's `learning_map`, 19 classes).
        class_names: name of learning class i+1; required with a custom `learning_map`.
        labels_dir: the label folder inside each sequence ("scribbles" for ScribbleKITTI).

    Raises:
        DatasetError: `root` holds no `sequences/` folder.
        ConfigError: a custom learning map without class names, or one that maps beyond them.
    """

    def __init__(
        self,
        root: Path | str,
        *,
        learning_map: Mapping[int, int] | None = None,
        class_names: Sequence[str] | None = None,
        labels_dir: str = "labels",
    ) -> None:
        self.root = _sequences_parent(Path(root).absolute())
        if learning_map is None:
            learning_map = LEARNING_MAP
            class_names = CLASS_NAMES if class_names is None else class_names
        elif class_names is None:
            raise ConfigError("SemanticKittiReader: pass class_names together with a custom learning_map")
        self._class_names = tuple(class_names)
        self._lut = learning_lut(learning_map, max_raw=SEMANTIC_MASK)
        top = max(learning_map.values(), default=0)
        if top > len(self._class_names):
            raise ConfigError(
                f"SemanticKittiReader: learning_map reaches class {top} but only {len(self._class_names)} "
                "class names were given"
            )
        self.labels_dir = labels_dir

    @property
    def dataset(self) -> str:
        """The dataset name stored in the outputs."""
        return DATASET_NAME

    @property
    def class_names(self) -> tuple[str, ...]:
        """Name of learning class i+1 (class 0 is ignore)."""
        return self._class_names

    def sequences(self, split: str | None = None) -> tuple[str, ...]:
        """The sequences present under `sequences/` (two-digit names), sorted; only those of the official
        `split` ("train", "valid", "test") when one is given.

        Raises:
            ConfigError: an unknown split name.
        """
        present = tuple(sorted(p.name for p in (self.root / "sequences").iterdir()
                               if p.is_dir() and _SEQUENCE.match(p.name)))
        if split is None:
            return present
        if split not in SPLITS:
            raise ConfigError(f"unknown SemanticKITTI split {split!r}; known: {sorted(SPLITS)}")
        return tuple(s for s in present if s in SPLITS[split])

    def calibration(self, sequence: str) -> dict[str, np.ndarray]:
        """calib.txt of `sequence`: "P0".."P3" and "Tr" (cam0_from_velo) as (4, 4) float64."""
        return read_calibration(self._sequence_dir(sequence) / "calib.txt")

    def scans(self, sequence: str) -> Iterator[KittiScan]:
        """The scans of `sequence` in index order; calib, poses and times are read once per call.

        Raises:
            DatasetError: the sequence or its velodyne folder is missing.
            CalibrationError: calib.txt has no usable Tr, or poses.txt has fewer lines than scans.
            DataFileError: times.txt has fewer lines than scans, or a label file is missing.
        """
        folder = self._sequence_dir(sequence)
        sequence = folder.name
        indices = _scan_indices(folder / "velodyne")
        cam0_from_velo = self.calibration(sequence)["Tr"]
        _check_rigid(cam0_from_velo, folder / "calib.txt")
        poses_path, times_path = folder / "poses.txt", folder / "times.txt"
        cam0_poses, times = read_poses(poses_path), read_times(times_path)
        needed = indices[-1] + 1 if indices else 0
        if len(cam0_poses) < needed:
            raise CalibrationError(
                f"poses file {poses_path} has {len(cam0_poses)} poses but {folder / 'velodyne'} holds scans up "
                f"to {indices[-1]:06d}; use the poses.txt that belongs to this sequence"
            )
        if len(times) < needed:
            raise DataFileError(
                f"times file {times_path} has {len(times)} lines but {folder / 'velodyne'} holds scans up to "
                f"{indices[-1]:06d}; re-extract the sequence"
            )
        poses = lidar_poses(cam0_poses[indices], cam0_from_velo)
        labels = folder / self.labels_dir
        has_labels = labels.is_dir()
        for k, index in enumerate(indices):
            label_path = labels / f"{index:06d}.label" if has_labels else None
            if label_path is not None and not label_path.is_file():
                raise DataFileError(f"label file {label_path} is missing although {labels} exists; re-extract it")
            yield KittiScan(
                dataset=DATASET_NAME,
                sequence=sequence,
                index=index,
                token=scan_token(sequence, index),
                velodyne_path=folder / "velodyne" / f"{index:06d}.bin",
                label_path=label_path,
                timestamp_s=float(times[index]),
                timestamp_us=int(round(float(times[index]) * 1e6)),
                global_from_lidar=poses[k],
                prev_token=scan_token(sequence, indices[k - 1]) if k > 0 else "",
                next_token=scan_token(sequence, indices[k + 1]) if k + 1 < len(indices) else "",
            )

    def read_scan(self, path: Path | str) -> np.ndarray:
        """(N, 4) float32 [x, y, z, remission] of a velodyne `.bin` (see `io.read_scan`)."""
        return read_scan(path)

    def read_labels(self, path: Path | str, n_points: int) -> np.ndarray:
        """(n_points,) uint8 learning classes (0 = ignore) of a `.label` file: (l & 0xFFFF) through the map.

        Raises:
            DataFileError: wrong length, or a semantic id the learning map does not define.
        """
        return learning_labels(read_raw_labels(path, n_points) & SEMANTIC_MASK, self._lut, where=path)

    def _sequence_dir(self, sequence: str | int) -> Path:
        name = f"{sequence:02d}" if isinstance(sequence, int) else str(sequence)
        folder = self.root / "sequences" / name
        if not _SEQUENCE.match(name) or not folder.is_dir():
            raise DatasetError(
                f"sequence {name!r} is not a folder of {self.root / 'sequences'}; present: {list(self.sequences())}"
            )
        return folder


def _sequences_parent(root: Path) -> Path:
    for candidate in (root, root / "dataset"):
        if (candidate / "sequences").is_dir():
            return candidate
    raise DatasetError(
        f"{root} holds no sequences/ folder (nor dataset/sequences/); pass the folder the SemanticKITTI "
        "archives extract into"
    )


def _scan_indices(velodyne: Path) -> list[int]:
    if not velodyne.is_dir():
        raise DatasetError(f"{velodyne} is missing; extract data_odometry_velodyne into this root")
    indices = []
    for path in velodyne.iterdir():
        if path.suffix == ".bin" and _SCAN.match(path.stem):
            indices.append(int(path.stem))
        else:
            logger.warning("ignoring %s: not a velodyne scan named XXXXXX.bin", path)
    return sorted(indices)


def _check_rigid(transform: np.ndarray, where: Path) -> None:
    rotation = transform[:3, :3]
    error = float(np.abs(rotation @ rotation.T - np.eye(3)).max())
    if error > RIGID_TOLERANCE or np.linalg.det(rotation) <= 0.0:
        raise CalibrationError(
            f"calibration file {where}: Tr's rotation block is not a rotation (|R R^T - I| = {error:.2e}, "
            f"tolerance {RIGID_TOLERANCE}); the file is corrupt"
        )
