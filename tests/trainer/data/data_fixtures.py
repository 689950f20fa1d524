"""A small output-folder writer for the data-loader tests, with known answers.

Unlike `write_synthetic_output`, it controls what the loader tests need: shard sizes, scene breaks
inside a shard (prev/next tokens), quarantined frames, a dense cloud made of real sweeps (the keyframe
points then K sweeps with one time lag each), and semantic superpixels (a fixed M = K per sample).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from superflow.schemas import (
    CAMERA_CHANNELS,
    CLASS_NAMES,
    FRAMES,
    MANIFEST,
    NUM_CAMERAS,
    SHARD,
    STATUS_OK,
    shard_relpath,
    write_group,
    write_table,
)
from superflow.synth.shard_folder import manifest_columns

SWEEP_LAG_S = 0.05  # sweep k of a sample has time lag k * SWEEP_LAG_S


@dataclass
class SampleTruth:
    """What the fixture wrote for one sample (sample-local ids, raw values)."""

    token: str
    shard: str
    index_in_shard: int
    prev: str | None
    next: str | None
    xyz: np.ndarray
    superpoint: np.ndarray
    dense_lag: np.ndarray
    pooled: np.ndarray


@dataclass
class Fixture:
    root: Path
    samples: dict[str, SampleTruth] = field(default_factory=dict)
    quarantined: list[str] = field(default_factory=list)

    @property
    def ok_tokens(self) -> set[str]:
        return set(self.samples)


def write_fixture(
    root: Path,
    rng: np.random.Generator,
    *,
    shard_sizes: tuple[int, ...] = (3,),
    scene_length: int | None = None,
    feature_dim: int = 4,
    sweeps: int = 2,
    semantic_classes: int | None = None,
    quarantined: int = 0,
    max_points: int = 12,
) -> Fixture:
    """Write shards of `shard_sizes` samples, frames.parquet (plus `quarantined` extra frames) and a
    manifest. Scenes break every `scene_length` samples of a shard (None: one scene per shard)."""
    fixture = Fixture(root=root)
    frames: dict[str, list[Any]] = {c.name: [] for c in FRAMES.columns}
    for shard_index, size in enumerate(shard_sizes):
        rel = shard_relpath(shard_index)
        tokens = [f"tok-{shard_index:02d}-{i:02d}" for i in range(size)]
        per_sample = [
            _sample(rng, feature_dim, sweeps, semantic_classes, max_points) for _ in range(size)
        ]
        arrays = _shard_arrays(per_sample, feature_dim)
        attrs = {
            "dataset": "fixture", "sample_tokens": tokens, "camera_channels": list(CAMERA_CHANNELS),
            "class_names": list(CLASS_NAMES), "num_sweeps": sweeps,
            "superpixel_backend": "semantic" if semantic_classes else "slic",
            "teacher": "demo-random-init", "feature_dim": feature_dim, "config_fingerprint": "0" * 16,
        }
        write_group(root / rel, SHARD, arrays, attrs)
        for i, (token, sample) in enumerate(zip(tokens, per_sample, strict=True)):
            starts_scene = scene_length is not None and i % scene_length == 0
            ends_scene = scene_length is not None and (i + 1) % scene_length == 0
            prev = tokens[i - 1] if i > 0 and not starts_scene else None
            nxt = tokens[i + 1] if i + 1 < size and not ends_scene else None
            fixture.samples[token] = SampleTruth(
                token, rel, i, prev, nxt, sample["points/xyz"], sample["points/superpoint"],
                sample["dense/time_lag_s"], sample["features/pooled"],
            )
            _frame_row(frames, token, rel, i, prev, nxt, sample, attrs, STATUS_OK)
    for q in range(quarantined):
        token = f"bad-{q:02d}"
        fixture.quarantined.append(token)
        _frame_row(frames, token, "", -1, None, None, None, {"superpixel_backend": "slic"}, "quarantined:test")
    write_table(root / FRAMES.path, FRAMES, frames)
    write_table(root / MANIFEST.path, MANIFEST, manifest_columns(frames))
    return fixture


def _sample(
    rng: np.random.Generator, e: int, sweeps: int, semantic: int | None, max_points: int
) -> dict[str, np.ndarray]:
    n = int(rng.integers(2, max_points + 1))
    m = semantic if semantic else int(rng.integers(1, 6))
    xyz = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    superpoint = rng.integers(-1, m, n).astype(np.int32)
    intensity = rng.uniform(0, 255, n).astype(np.float32)
    dense_xyz, dense_int, dense_sp, lags = [xyz], [intensity], [superpoint], [np.zeros(n, np.float32)]
    for k in range(1, sweeps + 1):
        count = int(rng.integers(1, max_points + 1))
        dense_xyz.append(rng.uniform(-20, 20, (count, 3)).astype(np.float32))
        dense_int.append(rng.uniform(0, 255, count).astype(np.float32))
        dense_sp.append(rng.integers(-1, m, count).astype(np.int32))
        lags.append(np.full(count, k * SWEEP_LAG_S, np.float32))
    pairs = min(n, 3)
    return {
        "points/xyz": xyz,
        "points/intensity": intensity,
        "points/ring": rng.integers(0, 32, n).astype(np.uint8),
        "points/label": rng.integers(0, 17, n).astype(np.uint8),
        "points/superpoint": superpoint,
        "dense/xyz": np.concatenate(dense_xyz),
        "dense/intensity": np.concatenate(dense_int),
        "dense/time_lag_s": np.concatenate(lags),
        "dense/superpoint": np.concatenate(dense_sp),
        "pairs/point_index": np.arange(pairs, dtype=np.int32),
        "pairs/camera": np.zeros(pairs, np.uint8),
        "pairs/uv": np.zeros((pairs, 2), np.float32),
        "superpixels/camera": np.full(m, -1 if semantic else 0, np.int16),
        "superpixels/class_id": (np.arange(m) if semantic else np.full(m, -1)).astype(np.int16),
        "superpixels/pixel_count": rng.integers(1, 100, m).astype(np.int32),
        "superpixels/point_count": np.bincount(superpoint[superpoint >= 0], minlength=m).astype(np.int32),
        "features/pooled": rng.standard_normal((m, e)).astype(np.float16),
    }


def _shard_arrays(samples: list[dict[str, np.ndarray]], e: int) -> dict[str, np.ndarray]:
    s = len(samples)
    out: dict[str, np.ndarray] = {}
    for key, arr in SHARD.arrays():
        if key.endswith("/offsets"):
            continue
        if key.startswith("calib/"):
            continue
        if samples:
            out[key] = np.concatenate([p[key] for p in samples])
        else:
            shape = tuple(e if d == "E" else (0 if isinstance(d, str) else d) for d in arr.shape)
            out[key] = np.zeros(shape, dtype=arr.dtype)
    for sub, first in (("points", "points/xyz"), ("dense", "dense/xyz"), ("pairs", "pairs/point_index"),
                       ("superpixels", "superpixels/camera"), ("features", "superpixels/camera")):
        counts = [len(p[first]) for p in samples]
        out[f"{sub}/offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    out["calib/cam_from_lidar"] = np.tile(np.eye(4), (s, NUM_CAMERAS, 1, 1))
    out["calib/intrinsics"] = np.tile(np.eye(3), (s, NUM_CAMERAS, 1, 1))
    out["calib/image_size"] = np.full((s, NUM_CAMERAS, 2), 64, np.int32)
    out["calib/global_from_lidar"] = np.tile(np.eye(4), (s, 1, 1))
    out["calib/timestamp_us"] = 1_600_000_000_000_000 + 500_000 * np.arange(s, dtype=np.int64)
    return out


def _frame_row(
    frames: dict[str, list[Any]], token: str, shard: str, index: int, prev: str | None, nxt: str | None,
    sample: dict[str, np.ndarray] | None, attrs: dict[str, Any], status: str,
) -> None:
    count = (lambda key: len(sample[key])) if sample is not None else (lambda key: 0)
    row = {
        "sample_token": token, "scene_token": f"scene-{shard}", "scene_name": f"scene-{shard}",
        "dataset": "fixture", "timestamp_us": 1_600_000_000_000_000 + 500_000 * max(index, 0),
        "shard": shard, "index_in_shard": index, "prev_sample_token": prev, "next_sample_token": nxt,
        "num_points": count("points/xyz"), "num_dense_points": count("dense/xyz"),
        "num_superpixels": count("superpixels/camera"), "global_from_lidar": np.eye(4).ravel().tolist(),
        "superpixel_backend": attrs["superpixel_backend"], "teacher": "demo-random-init", "status": status,
    }
    for name, value in row.items():
        frames[name].append(value)
