"""A tiny DAPS-3D-format dataset (DAPS-1 and optionally DAPS-2), scanned from `superflow.synth.grid_world`.

`write_synthetic_daps3d(out)` writes the official loader's root `out/Dataset/` (DATASETS.md section 8):

    daps-1/data/NN/clouds/NNNNNN.bin     float32 x, y, z, signal (Ouster-like, ~41 +- 8 as the authors'
                                         data_stats.yml gives); only the returns of a 64-beam OS0 (+-45 deg)
    daps-1/data/NN/labels/NNNNNN.label   int32 a point: SemanticKITTI raw ids, only 0, 10, 30, 40, 50 as in
                                         DAPS-1, instance ids (vehicles, people) in the upper 16 bits
    daps-1/params.yml                    the sensor parameters (our own few keys; the real file's are UNVERIFIED)
    daps-2/data/<name>/...               with `daps2=True`: DAPS-2's three sequence names, one scan each

The trap: the points live in `clouds/`, not SemanticKITTI's `velodyne/`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.grid_world import PERSON, POLE, ROAD, TRUNK, VEHICLE, VERGE, Lidar, SceneScan, raw_ids, scene_scans

LIDAR = Lidar(np.linspace(-45.0, 45.0, 64), height_m=0.8, max_range_m=50.0)  # a cleaning robot's central OS0
RAW_OF_PART = {ROAD: (40,), VERGE: (40, 0), TRUNK: (50,), POLE: (50,), VEHICLE: (10,), PERSON: (30,)}
DAPS2_SEQUENCES = ("38-18_7_72_90", "42-48_10_78_90", "44-18_11_15_32")
_PARAMS = "sensor:\n  name: Ouster OS0\n  fov_up: 45\n  fov_down: -45\nimg_prop:\n  width: 1024\n  height: 64\n"


@dataclass(frozen=True)
class SyntheticDaps3d:
    """What was written: `root` (the `Dataset/` folder) and, per set folder, its sequences' scan counts."""

    root: Path
    scans: dict[str, dict[str, int]]


def _write_scan(folder: Path, scan: SceneScan) -> None:
    returns, rng, number = scan.grid.returns(), scan.rng, scan.number
    part = returns.part
    signal = rng.normal(41.19, 7.98, len(part))
    atomic_write_bytes(folder / "clouds" / f"{number:06d}.bin",
                       np.column_stack([returns.xyz, signal]).astype("<f4").tobytes())
    semantic = raw_ids(part, RAW_OF_PART, rng)
    instance = np.where(np.isin(part, (VEHICLE, PERSON)), 1 + rng.integers(0, 20, len(part)), 0)
    atomic_write_bytes(folder / "labels" / f"{number:06d}.label",
                       (semantic | (instance << 16)).astype("<i4").tobytes())


def _write_set(folder: Path, sequences: dict[str, int], *, seed: int, set_index: int, columns: int) -> None:
    for i, (seq, count) in enumerate(sequences.items()):
        for scan in scene_scans(LIDAR, range(count), columns=columns, key=(seed, set_index, i), tags=(5, 6)):
            _write_scan(folder / "data" / seq, scan)
    atomic_write_bytes(folder / "params.yml", _PARAMS.encode())


def write_synthetic_daps3d(out: Path | str, *, sequences: Sequence[str] = ("00", "08"), scans_per_sequence: int = 3,
                           columns: int = 120, seed: int = 0, daps2: bool = False) -> SyntheticDaps3d:
    """Write a DAPS-3D-format `Dataset/` under `out`; same arguments -> same bytes.

    Args:
        out: the folder to write `Dataset/` into.
        sequences: DAPS-1's two-digit sequence names (00..10 in the release).
        scans_per_sequence: DAPS-1 scans per sequence, numbered from 000000.
        columns: firings per revolution (the OS0: 1024).
        seed: the worlds' seed.
        daps2: also write `daps-2/` with its three sequences, one scan each.

    Raises:
        ConfigError: bad names or counts.
    """
    names = tuple(sequences)
    if not names or len(set(names)) != len(names) or any(len(s) != 2 or not s.isdigit() for s in names):
        raise ConfigError(f"synthetic DAPS-3D: distinct two-digit sequences, got {list(names)}")
    if scans_per_sequence < 1 or not 8 <= columns <= 2048:
        raise ConfigError(f"synthetic DAPS-3D: scans_per_sequence >= 1 and 8..2048 columns, got "
                          f"{scans_per_sequence}, {columns}")
    root = Path(out) / "Dataset"
    scans = {"daps-1": {seq: scans_per_sequence for seq in names}}
    if daps2:
        scans["daps-2"] = {seq: 1 for seq in DAPS2_SEQUENCES}
    for k, (folder, sequences_of_set) in enumerate(scans.items()):
        _write_set(root / folder, sequences_of_set, seed=seed, set_index=k, columns=columns)
    return SyntheticDaps3d(root=root, scans=scans)
