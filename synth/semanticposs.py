"""A small SemanticPOSS-format dataset ray-cast from the synthetic world (camera-free).

`write_synthetic_semanticposs(out)` writes `out/dataset/sequences/NN/{velodyne/XXXXXX.bin,
labels/XXXXXX.label, tag/XXXXXX.tag, poses.txt, calib.txt}` in the format of SemanticPOSS's annotation
pipeline (DATASETS.md section 5), traps included:

- the sensor is a 40-beam Pandora-like LiDAR read as a 40 x `columns` range image (1800 columns as the
  Pandora; the beam elevations, -16..+7 deg evenly, are this writer's choice). Row 0 of the image is the
  TOP beam (so row order is not ring order); a cell whose return has intensity 0, or that has no return,
  writes no point;
- `.bin`: float32 x, y, z, intensity with intensity the 0..255 byte (some returns are made 0, i.e.
  dropped, so the tag has holes where a ray did hit something);
- `.tag`: one byte per cell, row-major, 1 where a point was written; the points are in the order of
  the 1-cells, so sum(tag) == N;
- `.label`: int32 per point, the raw SemanticPOSS id in the lower 16 bits and the instance id (people,
  riders, cars, bikes) in the upper 16; about 1 % of the points are 0 (unlabeled) or 1, 18, 19, 20
  ("not know", the generator's unknown / split / merged object codes), which the map ignores;
- `poses.txt` (KITTI form, cam0 poses with Tr of `kitti.cam0_from_velo`) and `calib.txt` (a `Tr:` line
  only: the release's calib content is UNVERIFIED). The adapter reads neither (`has_poses = False`).
Sequence NN is scene 100 + int(NN) of the synthetic world, driven at 10 Hz.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.base.geometry import invert_transform
from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.categories import RAW_INDEX
from superflow.synth.kitti import cam0_from_velo
from superflow.synth.scan_world import WorldScan, lidar_model, world_scans

logger = logging.getLogger(__name__)

BEAMS = 40
COLUMNS = 1800
ELEVATIONS_DEG: np.ndarray = np.linspace(-16.0, 7.0, BEAMS)
HEIGHT_M = 1.9
DROPPED_SHARE = 0.01  # returns written as intensity 0, so not written at all
UNKNOWN_SHARE = 0.01  # points the annotators left unlabelled (0) or "not know" (1, 18, 19, 20)
UNKNOWN_IDS = (0, 1, 18, 19, 20)
SCENE_OFFSET = 100

# raw SemanticKITTI id (synthetic labels) -> raw SemanticPOSS id; 99 (other-object) and 30 are refined below.
_POSS_OF_KITTI: dict[int, int] = {
    0: 0, 1: 1, 10: 7, 13: 7, 16: 7, 18: 7, 20: 7, 252: 7, 256: 7, 257: 7, 258: 7, 259: 7,
    11: 21, 15: 21, 31: 6, 32: 6, 253: 6, 255: 6, 30: 4, 254: 4,
    40: 22, 44: 22, 48: 22, 49: 22, 60: 22, 72: 22, 50: 15, 51: 17, 52: 19, 70: 9, 71: 8, 80: 13, 81: 10, 99: 20,
}
POSS_OF_KITTI = np.zeros(260, dtype=np.uint32)
for _kitti, _poss in _POSS_OF_KITTI.items():
    POSS_OF_KITTI[_kitti] = _poss
POSS_THINGS = (4, 5, 6, 7, 21)  # the ids that carry an instance id


@dataclass(frozen=True)
class SyntheticPoss:
    """What `write_synthetic_semanticposs` wrote: `root` (the folder holding `sequences/`), the
    sequences, the range-image width and the true LiDAR poses velo(0)_from_velo(i) per sequence."""

    root: Path
    sequences: tuple[str, ...]
    columns: int
    lidar_poses: dict[str, np.ndarray]


def poss_labels(scan: WorldScan, rng: np.random.Generator) -> np.ndarray:
    """(N,) uint32 SemanticPOSS label words: raw id | instance << 16 (things only); `UNKNOWN_SHARE` of the
    points get an id of `UNKNOWN_IDS` instead."""
    semantic_kitti, instance = scan.kitti & 0xFFFF, scan.kitti >> 16
    poss = POSS_OF_KITTI[semantic_kitti]
    other = semantic_kitti == 99
    poss[other & (scan.raw_class == RAW_INDEX["movable_object.trafficcone"])] = 16
    poss[other & (scan.raw_class == RAW_INDEX["movable_object.pushable_pullable"])] = 14
    poss[other & (scan.raw_class == RAW_INDEX["static_object.bicycle_rack"])] = 18
    poss[(poss == 4) & (instance % 2 == 0)] = 5  # "2+ person" for every other pedestrian
    unknown = rng.random(poss.size) < UNKNOWN_SHARE
    poss[unknown] = rng.choice(np.array(UNKNOWN_IDS, dtype=np.uint32), int(unknown.sum()))
    things = np.isin(poss, POSS_THINGS)
    return poss | np.where(things, instance, 0).astype(np.uint32) << 16


def range_image(scan: WorldScan, columns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The cells written: (tag (BEAMS * columns,) uint8, order (M,) int64 indices into the scan's points,
    in cell order). Row 0 is the top beam; returns drawn into `DROPPED_SHARE` count as intensity 0."""
    cells = (BEAMS - 1 - scan.ring) * columns + scan.column
    kept = (scan.intensity > 0) & (rng.random(scan.ring.size) >= DROPPED_SHARE)
    order = np.flatnonzero(kept)[np.argsort(cells[kept], kind="stable")]
    tag = np.zeros(BEAMS * columns, dtype=np.uint8)
    tag[cells[order]] = 1
    return tag, order


def _matrix_line(matrix: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(matrix, dtype=np.float64)[:3, :4].reshape(-1))


def _write_sequence(folder: Path, sequence: str, *, scans: int, seed: int, columns: int) -> np.ndarray:
    lidar = lidar_model(ELEVATIONS_DEG, azimuth_steps=columns, height_m=HEIGHT_M)
    poses = []
    for i, scan in enumerate(world_scans(SCENE_OFFSET + int(sequence), scans, seed=seed, lidar=lidar)):
        rng = np.random.default_rng([seed, int(sequence), i, 41])
        tag, order = range_image(scan, columns, rng)
        points = np.column_stack([scan.xyz[order], scan.intensity[order]]).astype("<f4")
        labels = poss_labels(scan, rng)[order].astype("<i4")  # int32 as the generator writes (l += instance << 16)
        atomic_write_bytes(folder / "velodyne" / f"{i:06d}.bin", points.tobytes())
        atomic_write_bytes(folder / "labels" / f"{i:06d}.label", labels.tobytes())
        atomic_write_bytes(folder / "tag" / f"{i:06d}.tag", tag.tobytes())
        poses.append(scan.velo0_from_velo)
    tr = cam0_from_velo()
    lines = "".join(_matrix_line(tr @ pose @ invert_transform(tr)) + "\n" for pose in poses)
    atomic_write_bytes(folder / "poses.txt", lines.encode())
    atomic_write_bytes(folder / "calib.txt", f"Tr: {_matrix_line(tr)}\n".encode())
    return np.asarray(poses)


def write_synthetic_semanticposs(out: Path | str, *, sequences: Sequence[str] = ("00", "03"),
                                 scans_per_sequence: int = 2, seed: int = 0, columns: int = COLUMNS) -> SyntheticPoss:
    """Write a SemanticPOSS-format dataset under `out/dataset/sequences/`; same arguments -> same bytes.

    Args:
        out: the folder to write `dataset/` into (files of the same names are replaced).
        sequences: two-digit sequence names (SemanticPOSS has 00-05; 03 is its validation sequence).
        scans_per_sequence: scans per sequence, 0.1 s apart.
        seed: the synthetic world's seed.
        columns: range-image columns (azimuth steps); SemanticPOSS's is 1800.

    Raises:
        ConfigError: a sequence name is not two digits, or a count is out of range.
    """
    names = tuple(str(s) for s in sequences)
    if not names or len(set(names)) != len(names) or any(len(s) != 2 or not s.isdigit() for s in names):
        raise ConfigError(f"synthetic SemanticPOSS: sequences must be distinct two-digit names, got {list(names)}")
    if scans_per_sequence < 1 or not 32 <= columns <= 8192:
        raise ConfigError(f"synthetic SemanticPOSS: scans_per_sequence must be >= 1 and columns within 32..8192, got "
                          f"{scans_per_sequence}, {columns}")
    root = Path(out) / "dataset"
    poses = {s: _write_sequence(root / "sequences" / s, s, scans=scans_per_sequence, seed=seed, columns=columns)
             for s in names}
    logger.info("synthetic SemanticPOSS %s: sequences %s, %d scans each", root, list(names), scans_per_sequence)
    return SyntheticPoss(root=root, sequences=names, columns=columns, lidar_poses=poses)
