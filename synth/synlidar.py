"""A tiny SynLiDAR-format dataset, scanned from `superflow.synth.grid_world`.

`write_synthetic_synlidar(out)` writes `out/SynLiDAR/NN/{velodyne/NNNNNN.bin, labels/NNNNNN.label}` as the
release lays it out (DATASETS.md section 7): float32 x, y, z, intensity (0..1 here; the real range is
UNVERIFIED) of the returns only (a simulated 64-beam HDL-64E-like LiDAR), and one little-endian uint32 a
point whose lower 16 bits are the raw SynLiDAR id. The trap: vehicles and people also carry an instance id
in the upper 16 bits, so a reader that does not mask with 0xFFFF sees ids the map does not hold.
Scan numbers are 000000.. per sequence; no poses, calib or times are written (SynLiDAR documents none).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.grid_world import PERSON, POLE, ROAD, TRUNK, VEHICLE, VERGE, Lidar, SceneScan, raw_ids, scene_scans

LIDAR = Lidar(np.linspace(-24.9, 2.0, 64), height_m=1.73, max_range_m=70.0)  # HDL-64E-like, lowest beam first
# grid_world part -> raw SynLiDAR ids: every map variant's special cases appear (pick-up and crowd, which
# COSMIX ignores; truck and bus, which GIPSO's 7 ignore; unlabeled and other-structure, ignored by all).
RAW_OF_PART = {ROAD: (8, 10), VERGE: (22, 9, 0, 19), TRUNK: (21, 20), POLE: (24, 23, 25),
               VEHICLE: (1, 2, 3, 4), PERSON: (13, 12, 15)}
_INTENSITY = np.array([0.0, 0.1, 0.3, 0.4, 0.6, 0.8, 0.5])


@dataclass(frozen=True)
class SyntheticSynLidar:
    """What was written: `root` (the SynLiDAR folder) and the number of scans of each sequence."""

    root: Path
    scans: dict[str, int]


def _write_scan(folder: Path, scan: SceneScan) -> None:
    returns, rng, number = scan.grid.returns(), scan.rng, scan.number
    part = returns.part
    intensity = np.clip(_INTENSITY[part] + rng.normal(0, 0.05, len(part)), 0.0, 1.0)
    points = np.column_stack([returns.xyz, intensity]).astype("<f4")
    semantic = raw_ids(part, RAW_OF_PART, rng)
    things = np.isin(part, (VEHICLE, PERSON))
    instance = np.where(things, 1 + rng.integers(0, 50, len(part)), 0)
    atomic_write_bytes(folder / "velodyne" / f"{number:06d}.bin", points.tobytes())
    atomic_write_bytes(folder / "labels" / f"{number:06d}.label",
                       (semantic.astype("<u4") | (instance.astype("<u4") << 16)).tobytes())


def write_synthetic_synlidar(out: Path | str, *, sequences: Sequence[str] = ("00", "01", "04"),
                             scans_per_sequence: int = 3, columns: int = 180, seed: int = 0) -> SyntheticSynLidar:
    """Write a SynLiDAR-format dataset under `out/SynLiDAR/`; same arguments -> same bytes.

    Args:
        out: the folder to write `SynLiDAR/` into.
        sequences: two-digit sequence names (the release has 00..12).
        scans_per_sequence: scans per sequence, numbered from 000000.
        columns: firings per revolution.
        seed: the worlds' seed.

    Raises:
        ConfigError: bad names or counts.
    """
    names = tuple(sequences)
    if not names or len(set(names)) != len(names) or any(len(s) != 2 or not s.isdigit() for s in names):
        raise ConfigError(f"synthetic SynLiDAR: distinct two-digit sequences, got {list(names)}")
    if scans_per_sequence < 1 or not 8 <= columns <= 4096:
        raise ConfigError(f"synthetic SynLiDAR: scans_per_sequence >= 1 and 8..4096 columns, got "
                          f"{scans_per_sequence}, {columns}")
    root = Path(out) / "SynLiDAR"
    for seq in names:
        for scan in scene_scans(LIDAR, range(scans_per_sequence), columns=columns, key=(seed, int(seq)), tags=(3, 4)):
            _write_scan(root / seq, scan)
    return SyntheticSynLidar(root=root, scans={seq: scans_per_sequence for seq in names})
