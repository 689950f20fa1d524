"""Stage `write`: one unit's samples assembled into one Zarr v3 training shard, plus its frame rows.

A shard holds one work unit (a time-ordered chunk of one scene), so a temporal triplet is local to one
shard. Variable-length data is concatenated over the shard's samples with an `offsets` array per
sub-group (`docs/SHARDS.md`). The shard is written atomically by `superflow.schemas.write_group`; the
stage returns the unit's `frames.parquet` rows, which the run merges at the end.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.dag import StageContext, StageResult
from superflow.pipeline.dag.fingerprint import digest
from superflow.schemas import CLASS_NAMES, SHARD, STATUS_OK, write_group

logger = logging.getLogger(__name__)


def _offsets(lengths: Sequence[int]) -> np.ndarray:
    out = np.zeros(len(lengths) + 1, dtype=np.int64)
    out[1:] = np.cumsum(lengths)
    return out


def _concat(parts: Sequence[np.ndarray], dtype: Any, tail: tuple[int, ...] = ()) -> np.ndarray:
    if not parts:
        return np.zeros((0, *tail), dtype=dtype)
    return np.concatenate([np.asarray(p, dtype=dtype).reshape(-1, *tail) for p in parts], axis=0)


def shard_arrays(tokens: Sequence[str], inputs: dict[str, Any]) -> dict[str, np.ndarray]:
    """The shard's arrays ("subgroup/name" -> array) for the samples `tokens`, in that order."""
    points = [inputs["points"][t] for t in tokens]
    sp = [inputs["superpoints"][t] for t in tokens]
    dense = [inputs["dense"][t] for t in tokens]
    pairs = [inputs["pairs"][t] for t in tokens]
    feats = [inputs["features"]["samples"][t]["pooled"] for t in tokens]
    cal = [inputs["calibration"][t] for t in tokens]
    e = int(inputs["features"]["meta"]["feature_dim"])
    m_offsets = _offsets([len(s["camera"]) for s in sp])
    return {
        "points/xyz": _concat([p["xyz"] for p in points], np.float32, (3,)),
        "points/intensity": _concat([p["intensity"] for p in points], np.float32),
        "points/ring": _concat([p["ring"] for p in points], np.uint8),
        "points/label": _concat([p["label"] for p in points], np.uint8),
        "points/superpoint": _concat([s["superpoint"] for s in sp], np.int32),
        "points/offsets": _offsets([len(p["xyz"]) for p in points]),
        "dense/xyz": _concat([d["xyz"] for d in dense], np.float32, (3,)),
        "dense/intensity": _concat([d["intensity"] for d in dense], np.float32),
        "dense/time_lag_s": _concat([d["time_lag_s"] for d in dense], np.float32),
        "dense/superpoint": _concat([d["superpoint"] for d in dense], np.int32),
        "dense/offsets": _offsets([len(d["xyz"]) for d in dense]),
        "pairs/point_index": _concat([p["point_index"] for p in pairs], np.int32),
        "pairs/camera": _concat([p["camera"] for p in pairs], np.uint8),
        "pairs/uv": _concat([p["uv"] for p in pairs], np.float32, (2,)),
        "pairs/offsets": _offsets([len(p["point_index"]) for p in pairs]),
        "superpixels/camera": _concat([s["camera"] for s in sp], np.int16),
        "superpixels/class_id": _concat([s["class_id"] for s in sp], np.int16),
        "superpixels/pixel_count": _concat([s["pixel_count"] for s in sp], np.int32),
        "superpixels/point_count": _concat([s["point_count"] for s in sp], np.int32),
        "superpixels/offsets": m_offsets,
        "features/pooled": _concat(feats, np.float16, (e,)),
        "features/offsets": m_offsets.copy(),
        "calib/cam_from_lidar": np.stack([c["cam_from_lidar"] for c in cal]).astype(np.float64),
        "calib/intrinsics": np.stack([c["intrinsics"] for c in cal]).astype(np.float64),
        "calib/image_size": np.stack([c["image_size"] for c in cal]).astype(np.int32),
        "calib/global_from_lidar": np.stack([c["global_from_lidar"] for c in cal]).astype(np.float64),
        "calib/timestamp_us": np.concatenate([c["timestamp_us"] for c in cal]).astype(np.int64),
    }


def run_write(ctx: StageContext) -> StageResult:
    """`frames`: the unit's frame rows; as a side effect, its shard under the output root."""
    root, rel = ctx.inputs["shard_path"]
    tokens = list(ctx.samples)
    records = ctx.inputs["dataset"].records
    meta = ctx.inputs["features"]["meta"]
    backend = str(ctx.config["superpixels.backend"])
    if tokens:
        arrays = shard_arrays(tokens, ctx.inputs)
        num_sweeps = max(int(ctx.inputs["dense"][t]["num_sweeps"][0]) for t in tokens)
        attrs = {
            "dataset": f"{ctx.config['dataset.name']}/{ctx.config['dataset.version']}",
            "sample_tokens": tokens,
            "camera_channels": list(ctx.config["dataset.cameras"]),
            "class_names": list(CLASS_NAMES),
            "num_sweeps": num_sweeps,
            "superpixel_backend": backend,
            "teacher": meta["teacher"],
            "feature_dim": int(meta["feature_dim"]),
            "config_fingerprint": digest({"config": dict(ctx.config), "samples": tokens}),
        }
        write_group(Path(root) / rel, SHARD, arrays, attrs)
    rows = []
    in_shard = set(tokens)
    for i, token in enumerate(tokens):
        cal, record = ctx.inputs["calibration"][token], records[token]
        near = ctx.inputs["neighbours"][token]
        rows.append({
            "sample_token": token,
            "scene_token": record.scene_token,
            "scene_name": record.scene_name,
            "dataset": f"{ctx.config['dataset.name']}/{ctx.config['dataset.version']}",
            "timestamp_us": int(cal["timestamp_us"][0]),
            "shard": rel,
            "index_in_shard": i,
            "prev_sample_token": near["prev"] if near["prev"] in in_shard else None,
            "next_sample_token": near["next"] if near["next"] in in_shard else None,
            "num_points": int(len(ctx.inputs["points"][token]["xyz"])),
            "num_dense_points": int(len(ctx.inputs["dense"][token]["xyz"])),
            "num_superpixels": int(len(ctx.inputs["superpoints"][token]["camera"])),
            "global_from_lidar": np.asarray(cal["global_from_lidar"], dtype=np.float64).reshape(16).tolist(),
            "superpixel_backend": backend,
            "teacher": meta["teacher"],
            "status": STATUS_OK,
        })
    return StageResult(outputs={"frames": rows})
