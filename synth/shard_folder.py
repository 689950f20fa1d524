"""An output folder as the pipeline leaves it (shards, frames.parquet, manifest.parquet) from packed shards.

The synthetic shard writers (`random_shards`, `semantic_shards`) make each shard's arrays their own way
and hand them here; the frame rows and the manifest are derived from the arrays, so the three files of
the folder agree by construction and pass the same validation as the pipeline's.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.schemas.frames import FrameRow, frames_columns
from superflow.schemas.groups import write_group
from superflow.schemas.index_tables import FRAMES, MANIFEST, STATUS_OK
from superflow.schemas.shards import SHARD, shard_relpath
from superflow.schemas.tables import write_table


@dataclass(frozen=True)
class SyntheticShard:
    """One shard to write: its packed SHARD arrays and attributes, and the scene of each of its samples.

    Attributes:
        arrays: "subgroup/name" -> the shard's array (offsets included), as `write_group` takes them.
        attrs: the shard's attributes; ``sample_tokens``, ``dataset``, ``superpixel_backend`` and
            ``teacher`` also fill the frame rows.
        scene_token: the scene token of every sample of the shard.
        scene_names: the scene name of each sample, in shard order.
    """

    arrays: Mapping[str, np.ndarray]
    attrs: Mapping[str, Any]
    scene_token: str
    scene_names: Sequence[str]


def write_output_folder(root: str | os.PathLike[str], shards: Sequence[SyntheticShard]) -> dict[str, Any]:
    """Write shard k as ``shard_relpath(k)``, then frames.parquet and manifest.parquet; returns the frames.

    Neighbours (prev / next) stay inside a shard. Returns the frames table as `frames_columns` gives it.
    """
    root = Path(root)
    rows: list[FrameRow] = []
    for index, shard in enumerate(shards):
        write_group(root / shard_relpath(index), SHARD, dict(shard.arrays), dict(shard.attrs))
        rows.extend(_frame_rows(shard, shard_relpath(index)))
    frames = frames_columns(rows)
    write_table(root / FRAMES.path, FRAMES, frames)
    write_table(root / MANIFEST.path, MANIFEST, manifest_columns(frames))
    return frames


def manifest_columns(frames: Mapping[str, Any]) -> dict[str, list[Any]]:
    """The manifest of a folder whose every frame was written: one ``ok`` row of the write stage each."""
    n = len(frames["sample_token"])
    return {
        "sample_token": list(frames["sample_token"]),
        "stage": ["write"] * n,
        "fingerprint": ["0" * 16] * n,
        "status": [STATUS_OK] * n,
        "reason": [None] * n,
        "shard": list(frames["shard"]),
    }


def _frame_rows(shard: SyntheticShard, relpath: str) -> list[FrameRow]:
    """One row per sample of a shard: counts from its offsets, time and pose from its calib arrays."""
    arrays, attrs = shard.arrays, shard.attrs
    tokens = list(attrs["sample_tokens"])
    points, dense, superpixels = (np.diff(arrays[f"{sub}/offsets"]) for sub in ("points", "dense", "superpixels"))
    return [
        FrameRow(
            sample_token=token,
            scene_token=shard.scene_token,
            scene_name=shard.scene_names[i],
            dataset=attrs["dataset"],
            timestamp_us=int(arrays["calib/timestamp_us"][i]),
            shard=relpath,
            index_in_shard=i,
            prev_sample_token=tokens[i - 1] if i > 0 else None,
            next_sample_token=tokens[i + 1] if i + 1 < len(tokens) else None,
            num_points=int(points[i]),
            num_dense_points=int(dense[i]),
            num_superpixels=int(superpixels[i]),
            global_from_lidar=arrays["calib/global_from_lidar"][i],
            superpixel_backend=attrs["superpixel_backend"],
            teacher=attrs["teacher"],
            status=STATUS_OK,
        )
        for i, token in enumerate(tokens)
    ]
