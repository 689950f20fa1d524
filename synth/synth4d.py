"""A tiny Synth4D-format dataset (one sensor set), scanned from `superflow.synth.grid_world`.

`write_synthetic_synth4d(out)` writes `out/Synth4D/` as GIPSO's README and loaders lay it out (DATASETS.md
section 9):

    <set>/<Town>/velodyne/<id>.npy   float32 (N, 4) x, y, z, intensity (0..1) of the returns
    <set>/<Town>/labels/<id>.npy     uint32 (N,) CARLA semantic tags
    <set>/<Town>/calib/<id>.npy      float64 (4, 4), the ego pose (the real file's content is UNVERIFIED)
    splits/<set>/{training,validation}_split.pkl   pickled dict town -> int64 array of ids: the frames
                                     at even positions of `frame_ids` train, the others validate

The trap: names are unpadded (`2.npy`, `10.npy`), as the loaders build `str(id) + '.npy'`, so a string
sort puts 10 before 2; the default ids include both. <set> is `kitti_synth` (HDL-64E) or
`nuscenes_synth` (HDL-32E).
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.base.geometry import transform_from
from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.rig import BEAM_ELEVATIONS_DEG
from superflow.synth.grid_world import PERSON, POLE, ROAD, TRUNK, VEHICLE, VERGE, Lidar, SceneScan, raw_ids, scene_scans

LIDARS = {"kitti_synth": Lidar(np.linspace(-24.9, 2.0, 64), height_m=1.73, max_range_m=70.0),
          "nuscenes_synth": Lidar(BEAM_ELEVATIONS_DEG, height_m=1.73, max_range_m=70.0)}
# grid_world part -> CARLA tags (ground 14 and traffic light 18 are ignored by the learning map).
RAW_OF_PART = {ROAD: (7, 6), VERGE: (22, 8, 14), TRUNK: (9,), POLE: (5, 12, 18), VEHICLE: (10,), PERSON: (4,)}
_INTENSITY = np.array([0.0, 0.2, 0.35, 0.5, 0.7, 0.9, 0.6])


@dataclass(frozen=True)
class SyntheticSynth4d:
    """What was written: `root` (the Synth4D folder), the sensor set and each town's frame ids per split."""

    root: Path
    sensor_set: str
    splits: dict[str, dict[str, tuple[int, ...]]]


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _write_frame(folder: Path, scan: SceneScan) -> None:
    returns, rng, frame = scan.grid.returns(), scan.rng, scan.number
    part = returns.part
    intensity = np.clip(_INTENSITY[part] + rng.normal(0, 0.05, len(part)), 0.0, 1.0)
    atomic_write_bytes(folder / "velodyne" / f"{frame}.npy",
                       _npy(np.column_stack([returns.xyz, intensity]).astype(np.float32)))
    atomic_write_bytes(folder / "labels" / f"{frame}.npy", _npy(raw_ids(part, RAW_OF_PART, rng).astype(np.uint32)))
    atomic_write_bytes(folder / "calib" / f"{frame}.npy", _npy(transform_from(np.eye(3), [scan.ego_x, 0.0, 0.0])))


def write_synthetic_synth4d(out: Path | str, *, sensor_set: str = "kitti_synth",
                            towns: Sequence[str] = ("Town03", "Town10HD"), frame_ids: Sequence[int] = (0, 1, 2, 10, 11),
                            columns: int = 90, seed: int = 0) -> SyntheticSynth4d:
    """Write a Synth4D-format dataset under `out/Synth4D/`; same arguments -> same bytes.

    Args:
        out: the folder to write `Synth4D/` into.
        sensor_set: `kitti_synth` (64 beams) or `nuscenes_synth` (32 beams).
        towns: CARLA town names.
        frame_ids: the frames of every town (the release: 0..4999).
        columns: firings per revolution.
        seed: the worlds' seed.

    Raises:
        ConfigError: an unknown sensor set, or bad towns or ids.
    """
    ids = tuple(sorted(set(int(i) for i in frame_ids)))
    if sensor_set not in LIDARS:
        raise ConfigError(f"synthetic Synth4D: sensor_set must be one of {sorted(LIDARS)}, got {sensor_set!r}")
    if not towns or len(set(towns)) != len(towns) or len(ids) < 2 or ids[0] < 0 or not 8 <= columns <= 4096:
        raise ConfigError(f"synthetic Synth4D: distinct towns, two or more frame ids >= 0 and 8..4096 columns, got "
                          f"{list(towns)}, {list(frame_ids)}, {columns}")
    root = Path(out) / "Synth4D"
    for t, town in enumerate(towns):
        for scan in scene_scans(LIDARS[sensor_set], ids, columns=columns, key=(seed, t), tags=(7, 8)):
            _write_frame(root / sensor_set / town, scan)
    splits = {"train": {town: ids[::2] for town in towns}, "validation": {town: ids[1::2] for town in towns}}
    for split, name in (("train", "training_split.pkl"), ("validation", "validation_split.pkl")):
        table = {town: np.array(frames, dtype=np.int64) for town, frames in splits[split].items()}
        atomic_write_bytes(root / "splits" / sensor_set / name, pickle.dumps(table))
    return SyntheticSynth4d(root=root, sensor_set=sensor_set, splits=splits)
