"""A small SemanticSTF-format dataset ray-cast from the synthetic world (camera-free).

`write_synthetic_semanticstf(out)` writes `out/SemanticSTF/{train,val,test}/{velodyne/NNNNNN.bin,
labels/NNNNNN.label}` and `val/val.txt` (lines `<name>,<weather>`) in SemanticSTF's format
(DATASETS.md section 6), traps included:

- `.bin`: **five float32 a point**: x, y, z, intensity (0..255) and a fifth value; the release's fifth
  is UNVERIFIED (probably the beam), this writer stores the beam (0 = lowest of 64) as a float;
- `.label`: int32 per point, the raw id as a whole (no instance bits): 1..19 the SemanticKITTI classes
  in compact ids (the SemanticKITTI learning class), 0 unlabeled, and **20 "invalid"** for the weather
  clutter this writer adds near the sensor (fog/snow returns, a few per cent of the points);
- the frames of a split are not a sequence: frame k of a split is cast in its own synthetic scene
  (scene 200 + 10 * split index + k), with no poses or times written.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.datasets.semantickitti.constants import LEARNING_MAP
from superflow.schemas.atomic import atomic_write_bytes
from superflow.schemas.errors import ConfigError
from superflow.synth.kitti import BEAMS_64_DEG, VELO_HEIGHT_M
from superflow.synth.scan_world import WorldScan, lidar_model, world_scans

logger = logging.getLogger(__name__)

SPLITS = ("train", "val", "test")
WEATHERS = ("dense_fog", "light_fog", "snow", "rain")
INVALID = 20
CLUTTER_SHARE = 0.03
SCENE_OFFSET = 200

STF_OF_KITTI = np.zeros(260, dtype=np.int32)  # raw SemanticKITTI id -> SemanticSTF raw id (its learning class)
for _raw, _learned in LEARNING_MAP.items():
    STF_OF_KITTI[_raw] = _learned


@dataclass(frozen=True)
class SyntheticStf:
    """What `write_synthetic_semanticstf` wrote: `root` (the `SemanticSTF/` folder), the frame names per
    split, and each val frame's weather (as val/val.txt says)."""

    root: Path
    frames: dict[str, tuple[str, ...]]
    weather: dict[str, str]


def weather_clutter(rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, 3) float32 points of fog/snow returns 1.5..8 m around the sensor, -1..2 m high."""
    radius = rng.uniform(1.5, 8.0, count)
    azimuth = rng.uniform(0.0, 2.0 * np.pi, count)
    return np.column_stack([radius * np.cos(azimuth), radius * np.sin(azimuth), rng.uniform(-1.0, 2.0, count)])


def stf_frame(scan: WorldScan, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(N, 5) float32 points (x, y, z, intensity, beam) and (N,) int32 labels of one frame, clutter included."""
    count = int(round(CLUTTER_SHARE * len(scan.xyz)))
    clutter = weather_clutter(rng, count)
    elevation = np.degrees(np.arctan2(clutter[:, 2], np.hypot(clutter[:, 0], clutter[:, 1])))
    beam = np.clip(np.searchsorted(BEAMS_64_DEG, elevation), 0, 63)
    points = np.vstack([np.column_stack([scan.xyz, scan.intensity, scan.ring]),
                        np.column_stack([clutter, rng.integers(1, 30, count), beam])]).astype("<f4")
    labels = np.concatenate([STF_OF_KITTI[scan.kitti & 0xFFFF], np.full(count, INVALID, np.int32)])
    order = rng.permutation(len(points))  # clutter mixed in, not appended
    return points[order], labels[order].astype("<i4")


def write_synthetic_semanticstf(out: Path | str, *, frames_per_split: Mapping[str, int] | None = None,
                                seed: int = 0, azimuth_steps: int = 360) -> SyntheticStf:
    """Write a SemanticSTF-format dataset under `out/SemanticSTF/`; same arguments -> same bytes.

    Args:
        out: the folder to write `SemanticSTF/` into.
        frames_per_split: frames per split folder (default train 2, val 2, test 1); a split given 0 or
            left out is not written.
        seed: the synthetic world's seed.
        azimuth_steps: firings per revolution of the 64-beam sensor.

    Raises:
        ConfigError: an unknown split or a negative count.
    """
    counts = dict(frames_per_split if frames_per_split is not None else {"train": 2, "val": 2, "test": 1})
    if set(counts) - set(SPLITS) or any(c < 0 for c in counts.values()) or not 32 <= azimuth_steps <= 8192:
        raise ConfigError(f"synthetic SemanticSTF: splits {list(SPLITS)} with counts >= 0 and azimuth_steps within "
                          f"32..8192, got {counts}, {azimuth_steps}")
    root = Path(out) / "SemanticSTF"
    lidar = lidar_model(BEAMS_64_DEG, azimuth_steps=azimuth_steps, height_m=VELO_HEIGHT_M)
    frames: dict[str, tuple[str, ...]] = {}
    weather: dict[str, str] = {}
    for s, split in enumerate(SPLITS):
        names = tuple(f"{k:06d}" for k in range(counts.get(split, 0)))
        for k, name in enumerate(names):
            scene = SCENE_OFFSET + 10 * s + k
            scan = next(world_scans(scene, 1, seed=seed, lidar=lidar, start_s=1.0 + 0.5 * k))
            points, labels = stf_frame(scan, np.random.default_rng([seed, scene, 5]))
            atomic_write_bytes(root / split / "velodyne" / f"{name}.bin", points.tobytes())
            atomic_write_bytes(root / split / "labels" / f"{name}.label", labels.tobytes())
            if split == "val":
                weather[name] = WEATHERS[k % len(WEATHERS)]
        frames[split] = names
    val = "".join(f"{name},{weather[name]}\n" for name in frames.get("val", ()))
    if frames.get("val"):
        atomic_write_bytes(root / "val" / "val.txt", val.encode())
    logger.info("synthetic SemanticSTF %s: %s", root, {k: len(v) for k, v in frames.items()})
    return SyntheticStf(root=root, frames=frames, weather=weather)
