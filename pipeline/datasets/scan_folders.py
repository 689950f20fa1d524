"""Datasets laid out as scenes of numbered scans, one points file and at most one label file per scan
(RELLIS-3D, SynLiDAR, DAPS-3D, Synth4D): the records, order, timestamps and stamps their adapters share,
the adapter base they subclass (`ScanFolderAdapter`), and the `.npy` loaders two of them need.

- A scan's **number** is its file stem read as an integer, so `000104.bin` and `104.npy` are both scan
  104 and a scene's scans sort numerically (`2.npy` before `10.npy`), never as strings.
- **Tokens** are `<scene>_<number:06d>`, unique across the dataset because scene names are.
- **Timestamps**: none of these datasets ships per-scan times, so scan n of a scene is stamped
  `n * period_us` (the sensor's nominal period): strictly increasing in n, and the gap between two
  listed scans says how many were skipped. prev/next are the adjacent *listed* scans of the scene.
- **Poses**: an adapter with poses passes `pose(scan) -> (4, 4)`; it is called in `record()`, so one bad
  pose line costs one scan. Without, every record carries the identity (the adapter's `has_poses` is
  False and nothing may use it as a pose).
"""

from __future__ import annotations

import io
import logging
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import CalibrationError, DataFileError, MissingRecordError, MissingTableError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.pipeline.datasets.files import MAX_POINTS, file_stat, read_regular
from superflow.pipeline.datasets.label_config import LabelConfig, learning_labels
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

RIGID_TOLERANCE = 1e-4  # poses written with 6-9 digits are orthonormal to ~1e-6, not exactly


@dataclass(frozen=True)
class ScanFiles:
    """One scan of a scene, without reading it: its number, its points file and its label file (None
    where the scene has no label folder, i.e. the scan is unlabelled)."""

    scene: str
    number: int
    points: Path
    labels: Path | None

    @property
    def token(self) -> str:
        return scan_token(self.scene, self.number)


def scan_token(scene: str, number: int) -> str:
    """The token of scan `number` of `scene`: "00000_000104"."""
    return f"{scene}_{number:06d}"


def numbered_files(folder: Path, suffixes: tuple[str, ...]) -> dict[int, Path]:
    """number -> file of the files in `folder` named `<digits><suffix>`, in number order (other names are
    logged and skipped).

    Raises:
        MissingTableError: `folder` is not a folder, or two files have the same number (`000001.bin` and
            `1.bin`, or `1.bin` and `1.npy`): which one is the scan is ambiguous.
    """
    if not folder.is_dir():
        raise MissingTableError(f"{folder} is not a folder")
    found: dict[int, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.suffix not in suffixes or not path.stem.isdigit():
            logger.warning("ignoring %s: not a scan file named <number>%s", path, "|".join(suffixes))
            continue
        number = int(path.stem)
        if number in found:
            raise MissingTableError(f"{found[number]} and {path} are both scan {number}; keep one of them")
        found[number] = path
    return dict(sorted(found.items()))


def check_rigid(pose: np.ndarray, where: str) -> np.ndarray:
    """`pose` as (4, 4) float64 when its rotation block is a rotation and its last row [0, 0, 0, 1].

    Raises:
        CalibrationError: naming `where` (the file and line the pose came from).
    """
    pose = np.asarray(pose, dtype=np.float64)
    rotation = pose[:3, :3]
    error = float(np.abs(rotation @ rotation.T - np.eye(3)).max())
    if (pose.shape != (4, 4) or not np.all(np.isfinite(pose)) or error > RIGID_TOLERANCE
            or np.linalg.det(rotation) <= 0.0 or not np.array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])):
        raise CalibrationError(f"{where} is not a rigid transform (|R R^T - I| = {error:.2e}, tolerance "
                               f"{RIGID_TOLERANCE}); the file is corrupt")
    return pose


def select_scenes(present: Sequence[str], split: str, scenes: Sequence[str], splits: Mapping[str, Sequence[str]], *,
                  dataset: str, root: Path, note: str = "") -> list[str]:
    """The scenes of the official `split` (its scene lists: `splits`) and of `scenes` among those `present`.

    Raises:
        ConfigError: an unknown split, a scene in `scenes` the selection does not have, or nothing selected.
    """
    selected = list(present)
    if split:
        if split not in splits:
            raise ConfigError(f"unknown {dataset} split {split!r}; known: {sorted(splits)}{note}")
        selected = [s for s in present if s in splits[split]]
    if scenes:
        unknown = sorted(set(scenes) - set(selected))
        if unknown:
            raise ConfigError(f"dataset.scenes names scenes {unknown}, which {root} does not hold"
                              f"{' in split ' + split if split else ''} (present: {selected})")
        selected = [s for s in selected if s in set(scenes)]
    if not selected:
        raise ConfigError(f"{dataset} split {split!r} selects none of the scenes of {root} (present: {list(present)}; "
                          f"the split's: {list(splits[split])})")
    return selected


class ScanFolders:
    """The scans of a dataset's selected scenes, in scene and number order, with their records.

    Args:
        dataset: the name records and outputs carry.
        root: the dataroot (stamps give paths relative to it).
        scans: scene -> its scans (any order; they are sorted by number). Empty scenes are dropped.
        period_us: the sensor's nominal scan period: scan n is stamped n * period_us.
        pose: scan -> its global_from_lidar (4, 4) float64 (raising CalibrationError for a bad one);
            None: the identity for every scan.
    """

    def __init__(self, dataset: str, root: Path, scans: Mapping[str, Sequence[ScanFiles]], *, period_us: int,
                 pose: Callable[[ScanFiles], np.ndarray] | None = None) -> None:
        self.dataset = dataset
        self.root = root
        self.period_us = period_us
        self._pose = pose
        self._scans: dict[str, ScanFiles] = {}
        self._order: dict[str, tuple[str, ...]] = {}
        for scene in sorted(scans):
            ordered = sorted(scans[scene], key=lambda s: s.number)
            if ordered:
                self._order[scene] = tuple(s.token for s in ordered)
                self._scans.update((s.token, s) for s in ordered)
        self._position = {token: (scene, i) for scene, tokens in self._order.items() for i, token in enumerate(tokens)}

    def scenes(self) -> tuple[SceneRecord, ...]:
        """Every scene with scans, sorted by name, its tokens by scan number."""
        return tuple(SceneRecord(scene, tokens) for scene, tokens in self._order.items())

    def files(self, token: str) -> ScanFiles:
        """The files of one scan (MissingRecordError for a token this dataset does not hold)."""
        if token not in self._scans:
            raise MissingRecordError(f"scan {token!r} is not among the selected scans of {self.root}")
        return self._scans[token]

    def timestamp_us(self, token: str) -> int:
        return self.files(token).number * self.period_us

    def record(self, token: str) -> KeyframeRecord:
        """The scan's record: its files, its pose (or the identity), its neighbours in the scene."""
        scan = self.files(token)
        scene, i = self._position[token]
        tokens = self._order[scene]
        prev = tokens[i - 1] if i > 0 else ""
        nxt = tokens[i + 1] if i + 1 < len(tokens) else ""
        pose = np.eye(4) if self._pose is None else self._pose(scan)
        return KeyframeRecord(
            dataset=self.dataset, scene_token=scene, scene_name=scene, sample_token=token, lidar_token=token,
            timestamp_us=self.timestamp_us(token), lidar_path=scan.points, lidarseg_path=scan.labels,
            global_from_lidar=pose, cameras=(), sweeps=(), prev_sample_token=prev, next_sample_token=nxt,
            prev_timestamp_us=self.timestamp_us(prev) if prev else 0,
            next_timestamp_us=self.timestamp_us(nxt) if nxt else 0)

    def stamp(self, token: str, *extra: Path) -> dict[str, Any]:
        """What the scan's record and loaders read: its points and label files and `extra` (a scene's
        poses, a split list), each as (relpath, size, mtime_ns), plus its number."""
        scan = self.files(token)
        files = [scan.points, *([scan.labels] if scan.labels is not None else []), *extra]
        return {"files": [file_stat(p, self.root) for p in files], "number": scan.number}


class ScanFolderAdapter(ABC):
    """The adapter the folder-of-scans datasets share: records and stamps from `index` (a `ScanFolders`,
    which also names the dataset), class names, learning labels and the dataset stamp from `config`.

    A dataset's adapter calls `__init__` with its learning map, then sets `index` from its own layout and
    split, and adds what it alone has: `title` (its name in messages), `has_poses`, `num_beams`, its
    file formats (`points`, `raw_labels`), `scene_files` and `own_stamp` where it reads more than a
    scan's own files, and `scan` where a scan is more than its points (RELLIS-3D's organised grid).
    Camera-free: the engine writes its scans layout.
    """

    has_cameras = False
    has_poses = False  # none documented: records carry the identity
    title = ""  # the dataset as messages name it, e.g. "DAPS-3D"
    index: ScanFolders

    def __init__(self, dataroot: Path | str, config: LabelConfig, *, max_raw: int) -> None:
        self.root = Path(dataroot).absolute()
        self.config = config
        self._lut = config.lut(max_raw)

    @property
    def name(self) -> str:
        return self.index.dataset

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.config.class_names

    def scenes(self) -> tuple[SceneRecord, ...]:
        return self.index.scenes()

    def record(self, token: str) -> KeyframeRecord:
        return self.index.record(token)

    @abstractmethod
    def points(self, path: Path) -> np.ndarray:
        """(N, 4) float32 x, y, z, intensity of one points file (DataFileError where it is unreadable)."""

    @abstractmethod
    def raw_labels(self, path: Path, n_points: int) -> np.ndarray:
        """(n_points,) integer raw semantic ids of one label file, instance bits stripped (DataFileError
        where it is unreadable or holds another count)."""

    def labels(self, record: KeyframeRecord, n_points: int) -> np.ndarray:
        """(n_points,) uint8 learning labels of the record's scan: 0 where it has no label file.

        Raises:
            DataFileError: from `raw_labels`, or a raw id outside the learning map.
        """
        if record.lidarseg_path is None:
            return np.zeros(n_points, np.uint8)
        return learning_labels(self.raw_labels(record.lidarseg_path, n_points), self._lut,
                               where=record.lidarseg_path)

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """Ring 0 (these files store no beam index); label 0 where the scene has no label folder.

        Raises:
            DataFileError: from `points` or `labels`.
        """
        points = self.points(record.lidar_path)
        n = points.shape[0]
        label = self.labels(record, n)
        return LidarScan(xyz=np.ascontiguousarray(points[:, :3]), intensity=np.ascontiguousarray(points[:, 3]),
                         ring=np.zeros(n, np.uint8), label=label)

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        raise DataFileError(f"{self.title} records carry no sweeps")

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError(f"the {self.title} adapter reads no camera images")

    def scene_files(self, token: str) -> list[Path]:
        """The files besides the scan's own that its record and loaders read (a scene's poses, a split list)."""
        return []

    def input_stamp(self, token: str) -> Any:
        return self.index.stamp(token, *self.scene_files(token))

    def own_stamp(self) -> dict[str, Any]:
        """The dataset's own entries of `dataset_stamp` (its release, what its loader drops)."""
        return {}

    def dataset_stamp(self) -> Any:
        return {**self.own_stamp(), "label_config": self.config.name,
                "learning_map": sorted(self.config.learning_map.items()), "classes": list(self.config.class_names)}


# A scan's `.npy` holds at most MAX_POINTS rows of NPY_MAX_COLUMNS 8-byte values, after its header
# (at most 64 KiB in format 1.0; 4 GiB in 2.0, which no point or label file needs).
NPY_HEADER_BYTES = 1 << 16
NPY_MAX_COLUMNS = 8
NPY_CAP = MAX_POINTS * NPY_MAX_COLUMNS * 8 + NPY_HEADER_BYTES


def read_npy(path: Path, *, what: str, max_bytes: int = NPY_CAP,
             cap_reason: str = f"at most {MAX_POINTS} rows of {NPY_MAX_COLUMNS} 8-byte values") -> np.ndarray:
    """Load a `.npy` file without running code from it (no pickles), read through `read_regular` (a FIFO,
    a device or a folder in its place is refused at once, and a file over `max_bytes` unread).

    Raises:
        DataFileError: missing, not a regular file, too large, truncated, not a `.npy` file, or an object
            (pickled) array.
    """
    data = read_regular(path, max_bytes=max_bytes, what=what, cap_reason=cap_reason)
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:  # truncated, not .npy, or holds pickled objects
        raise DataFileError(f"{what} {path} cannot be read as a .npy array ({e}); re-extract it") from e


def npy_points(path: Path, *, what: str, min_columns: int = 4) -> np.ndarray:
    """(N, 4) float32 x, y, z, intensity from a `.npy` array of N rows and at least `min_columns` (3 or 4)
    float columns; intensity 0 where the array has only x, y, z.

    Raises:
        DataFileError: unreadable, not a 2-D float array of enough columns, empty, or NaN/inf.
    """
    array = read_npy(path, what=what)
    if (array.ndim != 2 or array.shape[1] < min_columns or array.shape[0] == 0
            or not np.issubdtype(array.dtype, np.floating)):
        raise DataFileError(f"{what} {path} holds {array.dtype} {array.shape}; a non-empty (N, >={min_columns}) "
                            "float array x, y, z, intensity, ... is expected")
    points = np.zeros((array.shape[0], 4), np.float32)
    points[:, : min(4, array.shape[1])] = array[:, :4]
    if not np.all(np.isfinite(points)):
        raise DataFileError(f"{what} {path} holds NaN or infinite values; it is corrupt, re-extract it")
    return points


def npy_labels(path: Path, n_points: int, *, what: str) -> np.ndarray:
    """(n_points,) int64 raw ids from a `.npy` integer array of n_points values (any shape, e.g. (N, 1)).

    Raises:
        DataFileError: unreadable, not integers, or another count than n_points.
    """
    array = read_npy(path, what=what, max_bytes=n_points * 8 + NPY_HEADER_BYTES,
                     cap_reason=f"one 8-byte label per point of its {n_points}-point scan, after the header")
    if not np.issubdtype(array.dtype, np.integer):
        raise DataFileError(f"{what} {path} holds {array.dtype} values; integer label ids are expected")
    if array.size != n_points:
        raise DataFileError(f"{what} {path} holds {array.size} labels but its scan has {n_points} points; "
                            "the label file belongs to another scan or is truncated")
    return array.reshape(-1).astype(np.int64)
