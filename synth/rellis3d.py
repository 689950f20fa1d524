"""A tiny RELLIS-3D-format dataset (Ouster folders only), scanned from `superflow.synth.grid_world`.

`write_synthetic_rellis3d(out)` writes `out/Rellis-3D/` as the release lays it out (DATASETS.md section 4):

    pt_train.lst pt_val.lst pt_test.lst        `<scan path> <label path>` lines, relative to Rellis-3D/
    NNNNN/os1_cloud_node_kitti_bin/NNNNNN.bin  float32 x, y, z, intensity: the organised 64 x C grid,
                                               cell i = column i // 64, ring i % 64 (ring 0 the top beam),
                                               no-return cells written as all-zero points (the trap)
    NNNNN/os1_cloud_node_semantickitti_label_id/NNNNNN.label  uint32 raw RELLIS ids (0 = void at the
                                               zero points), instance bits 0 as in the released example
    NNNNN/poses.txt  line n = Tr @ velo(0)_from_velo(n) @ inv(Tr), so inv(Tr) @ P_n @ Tr gives the LiDAR
                     poses back; lines for every n up to the last scan (scan numbers need not start at 0)
    NNNNN/calib.txt  P0 and Tr lines (KITTI form), unless `calib=False`

Intensity is a raw Ouster-like value (0..1000) / 65535, as RELLIS-3D's converter stores it.
Split lists: every scan of all but the last sequence is `train`; the last sequence's first scan is `test`,
its others `valid`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.base.geometry import invert_transform, transform_from
from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.kitti import cam0_from_velo
from superflow.synth.grid_world import (
    NONE,
    PERSON,
    POLE,
    ROAD,
    TRUNK,
    VEHICLE,
    VERGE,
    Lidar,
    SceneScan,
    ego_path_x,
    raw_ids,
    scene_scans,
)

BEAMS = 64
LIDAR = Lidar(np.linspace(22.5, -22.5, BEAMS), height_m=1.2, max_range_m=60.0)  # OS1-64's +-22.5 deg, ring 0 on top
# grid_world part -> RELLIS-3D raw ids (the first for most points): off-road ground, vegetation, ...
RAW_OF_PART = {NONE: (0,), ROAD: (23, 31, 33), VERGE: (3, 19, 0), TRUNK: (4, 15), POLE: (5,), VEHICLE: (8, 27),
               PERSON: (17,)}
_RAW_INTENSITY = np.array([0.0, 300.0, 150.0, 200.0, 600.0, 800.0, 400.0])  # per part, before / 65535
POINTS_DIR = "os1_cloud_node_kitti_bin"
LABELS_DIR = "os1_cloud_node_semantickitti_label_id"


@dataclass(frozen=True)
class SyntheticRellis3d:
    """What was written: `root` (the Rellis-3D folder), scan numbers per sequence, and the true LiDAR
    poses velo(0)_from_velo(n) per sequence ({number: (4, 4) float64}) and Tr (4, 4)."""

    root: Path
    scans: dict[str, tuple[int, ...]]
    lidar_poses: dict[str, dict[int, np.ndarray]]
    cam0_from_velo: np.ndarray


def _line(matrix: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(matrix, dtype=np.float64)[:3, :4].reshape(-1))


def _write_scan(folder: Path, scan: SceneScan) -> None:
    grid, rng, number = scan.grid, scan.rng, scan.number
    intensity = np.where(grid.part == NONE, 0.0, _RAW_INTENSITY[grid.part] + rng.uniform(0, 200, len(grid.part)))
    points = np.column_stack([grid.xyz, intensity / 65535.0]).astype("<f4")
    atomic_write_bytes(folder / POINTS_DIR / f"{number:06d}.bin", points.tobytes())
    labels = raw_ids(grid.part, RAW_OF_PART, rng).astype("<u4")
    atomic_write_bytes(folder / LABELS_DIR / f"{number:06d}.label", labels.tobytes())


def _write_sequence(folder: Path, numbers: tuple[int, ...], *, seed: int, index: int, columns: int,
                    tr: np.ndarray, calib: bool) -> dict[int, np.ndarray]:
    for scan in scene_scans(LIDAR, numbers, columns=columns, key=(seed, index), tags=(1, 2)):
        _write_scan(folder, scan)
    lidar = {n: transform_from(np.eye(3), [float(x), 0.0, 0.0])
             for n, x in enumerate(ego_path_x(np.arange(max(numbers) + 1)))}
    velo_from_cam0 = invert_transform(tr)
    atomic_write_bytes(folder / "poses.txt",
                       "".join(_line(tr @ lidar[n] @ velo_from_cam0) + "\n" for n in sorted(lidar)).encode())
    if calib:
        p0 = np.array([[718.856, 0.0, 607.1928, 0.0], [0.0, 718.856, 185.2157, 0.0], [0.0, 0.0, 1.0, 0.0]])
        atomic_write_bytes(folder / "calib.txt", f"P0: {_line(p0)}\nTr: {_line(tr)}\n".encode())
    return {n: lidar[n] for n in numbers}


def _write_splits(root: Path, scans: dict[str, tuple[int, ...]]) -> None:
    def line(seq: str, n: int) -> str:
        return f"{seq}/{POINTS_DIR}/{n:06d}.bin {seq}/{LABELS_DIR}/{n:06d}.label\n"

    *train_seqs, last = sorted(scans)
    lists = {"pt_train.lst": [line(s, n) for s in train_seqs for n in scans[s]],
             "pt_val.lst": [line(last, n) for n in scans[last][1:]], "pt_test.lst": [line(last, scans[last][0])]}
    for name, lines in lists.items():
        atomic_write_bytes(root / name, "".join(lines).encode())


def write_synthetic_rellis3d(out: Path | str, *, sequences: Sequence[str] = ("00000", "00001"),
                             scan_numbers: Sequence[int] = (100, 101, 103), columns: int = 128, seed: int = 0,
                             calib: bool = True) -> SyntheticRellis3d:
    """Write a RELLIS-3D-format dataset under `out/Rellis-3D/`; same arguments -> same bytes.

    Args:
        out: the folder to write `Rellis-3D/` into.
        sequences: five-digit sequence names (two at least: the last one holds the valid/test lists).
        scan_numbers: the scan numbers of every sequence (a gap is allowed, as in the release).
        columns: grid columns (the release: 2048).
        seed: the worlds' seed.
        calib: write calib.txt (with Tr); False leaves it out (poses.txt is then the LiDAR poses).

    Raises:
        ConfigError: bad names or counts.
    """
    names = tuple(sequences)
    numbers = tuple(sorted(set(int(n) for n in scan_numbers)))
    if len(names) < 2 or len(set(names)) != len(names) or any(len(s) != 5 or not s.isdigit() for s in names):
        raise ConfigError(f"synthetic RELLIS-3D: two or more distinct five-digit sequences, got {list(names)}")
    if len(numbers) < 2 or numbers[0] < 0 or not 8 <= columns <= 2048:
        raise ConfigError(f"synthetic RELLIS-3D: two or more scan numbers >= 0 and 8..2048 columns, got "
                          f"{list(scan_numbers)}, {columns}")
    root = Path(out) / "Rellis-3D"
    tr = cam0_from_velo() if calib else np.eye(4)
    poses = {seq: _write_sequence(root / seq, numbers, seed=seed, index=i, columns=columns, tr=tr, calib=calib)
             for i, seq in enumerate(names)}
    scans = {seq: numbers for seq in names}
    _write_splits(root, scans)
    return SyntheticRellis3d(root=root, scans=scans, lidar_poses=poses, cam0_from_velo=tr)
