"""The batch layout the trainer's data loader produces and its training loop consumes.

Batching convention: the one of `superflow.trainer.sparse` — B clouds concatenated along dim 0 plus
an `offsets` (B+1,) int64 vector; sample b owns rows offsets[b]:offsets[b+1].

Superpixel ids: the shards store sample-local ids (0..M_i-1, -1 = none). In a batch they become
*batch-global* int64 ids: sample b's ids are shifted by `superpixel_offsets[b]` (the running sum of
the M_i), so `superpoint` indexes rows of `pooled` / `pixel_count` / `point_count` directly, at any
batch size (int64: no wraparound). For semantic superpixel backends M_i = K (the class vocabulary) for
every sample, so the batch-global id b*K + k names the same class of the same sample at t - dt, t and
t + dt: that is the correspondence the temporal losses (Eq. 6, 7) use.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class CloudBatch:
    """B point clouds (keyframe or dense), augmented, with their superpoints.

    Attributes:
        xyz: (N, 3) float32, metres, LiDAR frame after augmentation.
        features: (N, F) float32 per-point input features (intensity scaled to ~[0, 1]; the dense
            cloud adds the time lag in seconds as a second channel).
        offsets: (B+1,) int64.
        superpoint: (N,) int64 batch-global superpixel id, -1 where the point has none.
        label: (N,) int64 16-class label (0 = ignore); all 0 for the dense cloud.
    """

    xyz: Tensor
    features: Tensor
    offsets: Tensor
    superpoint: Tensor
    label: Tensor

    def to(self, device: torch.device | str) -> CloudBatch:
        return CloudBatch(*(t.to(device, non_blocking=True) for t in
                            (self.xyz, self.features, self.offsets, self.superpoint, self.label)))


@dataclass
class FrameBatch:
    """One time step of B samples: the sparse cloud, optionally the dense cloud, the superpixels.

    Attributes:
        sparse: the keyframe clouds.
        dense: the keyframe + K sweeps clouds (None when the loader was asked for no dense cloud).
        pooled: (M, E) float32 pooled teacher features, one row per batch-global superpixel id.
        pixel_count: (M,) int64 pixels of each superpixel (0 = empty).
        point_count: (M,) int64 keyframe points of each superpixel (0 = no point sees it).
        superpixel_offsets: (B+1,) int64, sample b's superpixels are rows offsets[b]:offsets[b+1].
        class_id: (M,) int64 superpixel class (-1 for class-agnostic backends).
        sample_tokens: the B sample tokens, in order.
    """

    sparse: CloudBatch
    dense: CloudBatch | None
    pooled: Tensor
    pixel_count: Tensor
    point_count: Tensor
    superpixel_offsets: Tensor
    class_id: Tensor
    sample_tokens: list[str]

    def to(self, device: torch.device | str) -> FrameBatch:
        return FrameBatch(
            sparse=self.sparse.to(device),
            dense=None if self.dense is None else self.dense.to(device),
            pooled=self.pooled.to(device, non_blocking=True),
            pixel_count=self.pixel_count.to(device),
            point_count=self.point_count.to(device),
            superpixel_offsets=self.superpixel_offsets.to(device),
            class_id=self.class_id.to(device),
            sample_tokens=self.sample_tokens,
        )


@dataclass
class TripletBatch:
    """The temporal triplet (t - dt, t, t + dt) of B samples.

    `prev`/`next` are None when the loader was built without temporal frames. At a scene's ends (no
    neighbour at t - dt or t + dt in the shard) the sample itself stands in for the missing neighbour
    and `prev_is_fallback`/`next_is_fallback` (B,) bool say so; the temporal losses skip those samples.
    """

    current: FrameBatch
    prev: FrameBatch | None
    next: FrameBatch | None
    prev_is_fallback: Tensor
    next_is_fallback: Tensor

    def to(self, device: torch.device | str) -> TripletBatch:
        return TripletBatch(
            current=self.current.to(device),
            prev=None if self.prev is None else self.prev.to(device),
            next=None if self.next is None else self.next.to(device),
            prev_is_fallback=self.prev_is_fallback.to(device),
            next_is_fallback=self.next_is_fallback.to(device),
        )
