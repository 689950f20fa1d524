"""A tiny `superflow.scans` folder with known answers, and tiny downstream configs, for the downstream tests.

The world of each scene is static: one fixed set of global points (a road plane, box-shaped cars, thin
poles) seen from an ego that drives along +x, ``EGO_STEP_M`` per scan. Every scan of a scene holds the
*same* global points, so in the global frame scan t's points coincide exactly with those of t-1 and t+1:
temporal voting finds a neighbour for every point (n = 3 inside a scene, 2 at its ends). The class is
learnable from the points alone (height and reflectance depend on it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.schemas import FRAMES, STATUS_OK, write_group, write_table
from superflow.schemas.scans import POSES_DATASET, POSES_NONE, SCANS, scans_relpath
from superflow.schemas.config import resolve_config
from superflow.trainer.downstream.config import DownstreamConfig

CLASS_NAMES = ("road", "car", "pole")
EGO_STEP_M = 2.0
_DT_US = 100_000

# A 1/8-width MinkUNet-18 on 0.4 m voxels, batches of 2, no progress bar: seconds on one CPU thread.
TINY = (
    "model.backbone=minkunet18",
    "model.width_scale=0.125",
    "model.voxel_size=0.4",
    "data.batch_size=2",
    "run.progress=false",
    "run.log_every=1",
    "run.device=cpu",
)
NO_AUGMENT = (
    "data.augment.rotate_z=false",
    "data.augment.flip_x=false",
    "data.augment.flip_y=false",
    "data.augment.scale=false",
)


def tiny_config(*overrides: str) -> DownstreamConfig:
    """`DownstreamConfig` with `TINY` and then ``overrides``."""
    return resolve_config(DownstreamConfig, None, [*TINY, *overrides])


def _static_world(rng: np.random.Generator, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, 3) global xyz, (P,) intensity and (P,) label 1..3 (about 5% relabelled 0 = ignore)."""
    kind = rng.choice(3, size=points, p=[0.6, 0.3, 0.1])
    x = rng.uniform(-10.0, 30.0, points)
    y = rng.uniform(-12.0, 12.0, points)
    z = np.where(kind == 0, -1.8 + rng.normal(0, 0.02, points),
                 np.where(kind == 1, rng.uniform(-1.8, -0.3, points), rng.uniform(-1.8, 2.5, points)))
    # Cars sit in two lanes, poles on the kerbs: position, height and reflectance all tell the class.
    y = np.where(kind == 1, np.sign(y) * 3.5 + rng.uniform(-0.9, 0.9, points), y)
    y = np.where(kind == 2, np.sign(y) * 8.0 + rng.uniform(-0.1, 0.1, points), y)
    intensity = np.clip(np.array([20.0, 120.0, 220.0])[kind] + rng.normal(0, 10, points), 0, 255)
    label = (kind + 1).astype(np.uint8)
    label[rng.random(points) < 0.05] = 0
    return np.stack([x, y, z], axis=1), intensity.astype(np.float32), label


def write_scans_folder(root: Path, *, scenes: int = 2, scans_per_scene: int = 3, points: int = 400, seed: int = 0,
                       poses: str = POSES_DATASET, dataset: str = "tiny-static") -> Path:
    """Write ``root/frames.parquet`` + one scans group per scene (scene-0000, scene-0001, ...).

    ``poses`` is the groups' attr: ``"none"`` writes a dataset without poses (the identity is stored, as
    the scans layout does for one; the scans' points are then each in their own frame only).
    """
    rng = np.random.default_rng(seed)
    frames: dict[str, list[Any]] = {c.name: [] for c in FRAMES.columns}
    for scene in range(scenes):
        world_xyz, intensity, label = _static_world(rng, points)
        world_xyz[:, 0] += 100.0 * scene  # scenes lie apart in the global frame, each scan near its own origin
        tokens = [f"scan-{scene:02d}-{i:02d}" for i in range(scans_per_scene)]
        ego = []
        for i in range(scans_per_scene):
            pose = np.eye(4)
            pose[0, 3] = EGO_STEP_M * i + 100.0 * scene
            ego.append(pose)
        xyz = [(world_xyz - pose[:3, 3]).astype(np.float32) for pose in ego]
        stored = [np.eye(4) for _ in ego] if poses == POSES_NONE else ego
        start = 1_700_000_000_000_000 + scene * 3_600_000_000
        arrays = {
            "points/xyz": np.concatenate(xyz),
            "points/intensity": np.tile(intensity, scans_per_scene),
            "points/ring": np.zeros(points * scans_per_scene, np.uint8),
            "points/label": np.tile(label, scans_per_scene),
            "points/offsets": np.arange(0, points * (scans_per_scene + 1), points, dtype=np.int64),
            "calib/global_from_lidar": np.stack(stored),
            "calib/timestamp_us": start + _DT_US * np.arange(scans_per_scene, dtype=np.int64),
        }
        attrs = {"dataset": dataset, "sample_tokens": tokens, "class_names": list(CLASS_NAMES), "poses": poses}
        write_group(root / scans_relpath(scene), SCANS, arrays, attrs)
        for i, token in enumerate(tokens):
            row = {
                "sample_token": token, "scene_token": f"tok-{scene}", "scene_name": f"scene-{scene:04d}",
                "dataset": dataset, "timestamp_us": int(arrays["calib/timestamp_us"][i]),
                "shard": scans_relpath(scene), "index_in_shard": i,
                "prev_sample_token": tokens[i - 1] if i > 0 else None,
                "next_sample_token": tokens[i + 1] if i + 1 < scans_per_scene else None,
                "num_points": points, "num_dense_points": 0, "num_superpixels": 0,
                "global_from_lidar": stored[i].ravel().tolist(), "superpixel_backend": "", "teacher": "",
                "status": STATUS_OK,
            }
            for name, value in row.items():
                frames[name].append(value)
    write_table(root / FRAMES.path, FRAMES, frames)
    return root
