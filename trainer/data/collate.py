"""Collate `SampleItem`s into a `TripletBatch`: concatenation plus offsets, ids made batch-global.

Per frame (t - dt, t, t + dt separately): clouds are concatenated with (B+1,) int64 offsets; sample
b's superpoint ids are shifted by the running sum of M_0..M_{b-1} of *that frame's* superpixels, so they
index the frame's concatenated `pooled` rows directly (-1 stays -1); everything integer becomes int64
and pooled features float32.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from superflow.trainer.data.arrays import CloudArrays, FrameArrays, SampleItem
from superflow.trainer.data.batch import CloudBatch, FrameBatch, TripletBatch
from superflow.trainer.data.reader import FEATURES_HINT
from superflow.trainer.errors import TrainerError


def collate_triplets(items: Sequence[SampleItem]) -> TripletBatch:
    """A `TripletBatch` of B = len(items) samples (the `collate_fn` of `build_loader`)."""
    if not items:
        raise TrainerError("collate_triplets got no sample; the loader should never yield an empty batch")
    temporal = {item.prev is not None and item.next is not None for item in items}
    if len(temporal) != 1:
        raise TrainerError("collate_triplets got a mix of samples with and without temporal neighbours")
    current = collate_frames([item.current for item in items])
    prev = nxt = None
    if temporal.pop():
        prev = collate_frames([item.prev for item in items if item.prev is not None])
        nxt = collate_frames([item.next for item in items if item.next is not None])
    return TripletBatch(
        current=current,
        prev=prev,
        next=nxt,
        prev_is_fallback=torch.tensor([item.prev_is_fallback for item in items], dtype=torch.bool),
        next_is_fallback=torch.tensor([item.next_is_fallback for item in items], dtype=torch.bool),
    )


def collate_frames(frames: Sequence[FrameArrays]) -> FrameBatch:
    """One time step of B frames as a `FrameBatch` (see `batch.py` for the layout)."""
    dims = {f.pooled.shape[1] for f in frames}
    if len(dims) != 1:
        raise TrainerError(
            f"samples {[f.token for f in frames]} have teacher features of different dimensions "
            f"{sorted(dims)}, so their shards were built by different teachers; " + FEATURES_HINT
        )
    counts = np.array([f.num_superpixels for f in frames], dtype=np.int64)
    superpixel_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    has_dense = {f.dense is not None for f in frames}
    if len(has_dense) != 1:
        raise TrainerError("collate_frames got a mix of frames with and without a dense cloud")
    sparse = collate_clouds([f.sparse for f in frames], superpixel_offsets)
    dense = None
    if has_dense.pop():
        dense = collate_clouds([f.dense for f in frames if f.dense is not None], superpixel_offsets)
    return FrameBatch(
        sparse=sparse,
        dense=dense,
        pooled=torch.from_numpy(np.concatenate([f.pooled for f in frames]).astype(np.float32)),
        pixel_count=_int64([f.pixel_count for f in frames]),
        point_count=_int64([f.point_count for f in frames]),
        superpixel_offsets=torch.from_numpy(superpixel_offsets),
        class_id=_int64([f.class_id for f in frames]),
        sample_tokens=[f.token for f in frames],
    )


def collate_clouds(clouds: Sequence[CloudArrays], superpixel_offsets: np.ndarray) -> CloudBatch:
    """B clouds concatenated; superpoint ids shifted by `superpixel_offsets` ((B+1,) int64)."""
    sizes = np.array([len(c) for c in clouds], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    local = np.concatenate([c.superpoint for c in clouds]).astype(np.int64)
    shift = np.repeat(superpixel_offsets[:-1], sizes)
    superpoint = np.where(local >= 0, local + shift, -1)
    return CloudBatch(
        xyz=torch.from_numpy(np.concatenate([c.xyz for c in clouds]).astype(np.float32, copy=False)),
        features=torch.from_numpy(
            np.concatenate([c.features for c in clouds]).astype(np.float32, copy=False)
        ),
        offsets=torch.from_numpy(offsets),
        superpoint=torch.from_numpy(superpoint),
        label=_int64([c.label for c in clouds]),
    )


def _int64(parts: Sequence[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.concatenate(parts).astype(np.int64))
