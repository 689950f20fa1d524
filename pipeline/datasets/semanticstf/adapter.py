"""The SemanticSTF adapter (DATASETS.md section 6): adverse-weather scans in split folders.

Layout (xiaoaoran/SemanticSTF README): `SemanticSTF/{train,val,test}/velodyne/<name>.bin` and
`.../labels/<name>.label` (plus `val/val.txt`, lines `<name>,<weather>`, and `semanticstf.yaml`, neither
needed here). The dataroot is the folder holding the split folders, or the one holding `SemanticSTF/`.
It only looks like the KITTI layout: there are no sequences, and

- **a point is 5 float32** (x, y, z, intensity, and a fifth value whose meaning is UNVERIFIED,
  probably the beam): the record is 20 bytes, a file of another size is a DataFileError; the fifth is
  read and dropped (ring 0), intensity is the 0..255 value as stored (the official loader divides by 255
  when it feeds its network; this adapter stores what the file holds);
- **a label is the whole int32** (no 16-bit mask: the official loader reads the value as is), 0..20,
  mapped with `semanticstf.yaml` (SemanticKITTI's 19 classes with compact ids; 0 unlabeled and 20
  invalid are ignored); a value beyond the map is a DataFileError naming the file.

Scenes are the split folders present (`dataset.split` = one of train, val, test, the folder names),
samples their scans sorted by name, tokens "<split>_<name>". The frames are not a sequence and have no
poses or times: `has_poses = False` (identity poses, temporal voting says it cannot vote), and scan k of
a split gets time k * 0.1 s only to keep the records' times strictly increasing.
Sensor: STF's Velodyne HDL-64 S3D (UNVERIFIED), `BEAMS` = 64.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, DatasetError, MissingRecordError
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, LidarScan, SceneRecord, SweepFrame
from superflow.pipeline.datasets.files import file_stat, read_float_records
from superflow.pipeline.datasets.kitti_layout.io import read_raw_labels
from superflow.pipeline.datasets.label_config import learning_labels, resolve_label_config
from superflow.schemas.errors import ConfigError

DATASET_NAME = "semanticstf"
BEAMS = 64
POINT_DIMS = 5  # x, y, z, intensity, (UNVERIFIED, dropped)
SPLITS: tuple[str, ...] = ("train", "val", "test")
FRAME_PERIOD_US = 100_000
LABEL_CONFIGS = Path(__file__).parent
DEFAULT_LABEL_CONFIG = "semanticstf"


def stf_root(dataroot: Path) -> Path:
    """`dataroot` or `dataroot/SemanticSTF`, whichever holds a `<split>/velodyne/` folder."""
    for candidate in (dataroot, dataroot / "SemanticSTF"):
        if any((candidate / split / "velodyne").is_dir() for split in SPLITS):
            return candidate
    expected = ", ".join(f"{split}/velodyne/" for split in SPLITS)
    raise DatasetError(f"{dataroot} holds none of SemanticSTF's split folders {expected} (nor SemanticSTF/<split>/"
                       "velodyne/); pass the SemanticSTF folder (docs/datasets/semanticstf.md)")


def _splits(root: Path, split: str, scenes: tuple[str, ...]) -> tuple[str, ...]:
    """The split folders to read, sorted: `split` ("" : every one present) narrowed to `scenes`.

    Raises:
        ConfigError: a name SemanticSTF has not, a scene outside `split`, or a split folder absent.
    """
    for what, names in (("dataset.split", (split,) if split else ()), ("dataset.scenes", scenes)):
        unknown = sorted(set(names) - set(SPLITS))
        if unknown:
            raise ConfigError(f"{what}={list(names)}: SemanticSTF's scenes are its split folders {list(SPLITS)}")
    if split and set(scenes) - {split}:
        raise ConfigError(f"dataset.scenes={list(scenes)} names split folders outside dataset.split={split!r}")
    present = tuple(sorted(s for s in SPLITS if (root / s / "velodyne").is_dir()))
    wanted = scenes or ((split,) if split else present)
    missing = sorted(set(wanted) - set(present))
    if missing:
        raise ConfigError(f"{root} holds no {', '.join(m + '/velodyne/' for m in missing)} (present: {list(present)})")
    return tuple(s for s in present if s in wanted)


class SemanticStfAdapter:
    """The split folders of one SemanticSTF root (see the module docstring)."""

    name = DATASET_NAME
    has_cameras = False
    has_poses = False

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> None:
        self.root = stf_root(Path(dataroot).absolute())
        self.label_config = resolve_label_config(label_config, folder=LABEL_CONFIGS, default=DEFAULT_LABEL_CONFIG,
                                                 dataset=DATASET_NAME)
        self._lut = self.label_config.lut(max(self.label_config.learning_map))
        self._frames: dict[str, tuple[str, str, int]] = {}  # token -> (split, name, index in the split)
        self._scenes: list[SceneRecord] = []
        for scene in _splits(self.root, split, scenes):
            names = sorted(p.stem for p in (self.root / scene / "velodyne").glob("*.bin") if p.is_file())
            tokens = tuple(f"{scene}_{name}" for name in names)
            self._frames.update((t, (scene, n, k)) for k, (t, n) in enumerate(zip(tokens, names)))
            self._scenes.append(SceneRecord(scene, tokens))

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.label_config.class_names

    def scenes(self) -> tuple[SceneRecord, ...]:
        return tuple(self._scenes)

    def _frame(self, token: str) -> tuple[str, str, int]:
        if token not in self._frames:
            raise MissingRecordError(f"scan {token!r} is not in {self.root}")
        return self._frames[token]

    def _paths(self, split: str, name: str) -> tuple[Path, Path | None]:
        labels = self.root / split / "labels"
        return (self.root / split / "velodyne" / f"{name}.bin",
                labels / f"{name}.label" if labels.is_dir() else None)

    def record(self, token: str) -> KeyframeRecord:
        split, name, k = self._frame(token)
        tokens = next(s.sample_tokens for s in self._scenes if s.name == split)
        points, labels = self._paths(split, name)
        prev_token, next_token = (tokens[k - 1] if k > 0 else ""), (tokens[k + 1] if k + 1 < len(tokens) else "")
        return KeyframeRecord(
            dataset=DATASET_NAME, scene_token=split, scene_name=split, sample_token=token, lidar_token=token,
            timestamp_us=k * FRAME_PERIOD_US, lidar_path=points, lidarseg_path=labels, global_from_lidar=np.eye(4),
            cameras=(), sweeps=(), prev_sample_token=prev_token, next_sample_token=next_token,
            prev_timestamp_us=(k - 1) * FRAME_PERIOD_US if prev_token else 0,
            next_timestamp_us=(k + 1) * FRAME_PERIOD_US if next_token else 0,
        )

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """x, y, z, intensity of the 5-float points; learning labels of the whole label values."""
        points = read_float_records(record.lidar_path, POINT_DIMS, what="SemanticSTF scan (5 float32 a point)")
        n = points.shape[0]
        label = np.zeros(n, dtype=np.uint8)
        if record.lidarseg_path is not None:
            label = learning_labels(read_raw_labels(record.lidarseg_path, n), self._lut, where=record.lidarseg_path)
        return LidarScan(xyz=np.ascontiguousarray(points[:, :3]), intensity=np.ascontiguousarray(points[:, 3]),
                         ring=np.zeros(n, dtype=np.uint8), label=label)

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        raise DataFileError("SemanticSTF records carry no sweeps")

    def image(self, camera: CameraFrame) -> np.ndarray:
        raise DataFileError("the SemanticSTF adapter reads no camera images")

    def input_stamp(self, token: str) -> Any:
        """The scan's point and label files (size, mtime_ns; the label file listed even when absent)."""
        split, name, k = self._frame(token)
        points, labels = self._paths(split, name)
        files = [points, labels if labels is not None else self.root / split / "labels" / f"{name}.label"]
        return {"files": [file_stat(p, self.root) for p in files], "index": k}

    def dataset_stamp(self) -> Any:
        return {"learning_map": sorted(self.label_config.learning_map.items()), "classes": list(self.class_names)}
