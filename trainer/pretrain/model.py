"""The module trained during pretraining: the 3D backbone plus both projection heads.

One `forward` per step computes every embedding the objectives need, so DDP sees one forward and one
backward per step. All clouds of the step (the keyframe clouds at t, t - dt, t + dt and the dense cloud
at t) are voxelised together as one batch of up to 4B samples and go through the backbone in a single
call: the batch index keeps the samples apart in the convolutions, and one large call is faster than
four small ones on a GPU. BatchNorm statistics are therefore taken over all of the step's clouds.

Input features: both clouds carry the loader's layout (`trainer.data.arrays.NUM_POINT_FEATURES`
columns: scaled intensity, time lag in seconds, 0 for keyframe points), so one backbone reads both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from superflow.trainer.data.batch import CloudBatch, FrameBatch, TripletBatch
from superflow.trainer.errors import TrainerError
from superflow.trainer.models import BACKBONES
from superflow.trainer.models.minkunet import MinkUNet, MinkUNetConfig
from superflow.trainer.pretrain.heads import ImageHead, PointHead
from superflow.trainer.sparse.voxelize import VoxelSpec, Voxelized, voxelize


@dataclass(eq=False)
class FrameEmbeddings:
    """One time step's embeddings, rows indexed by the frame's batch-global superpixel id.

    Attributes:
        q: (M, C) superpoint embeddings as ``loss.normalize`` makes them (`PointHead`: unit rows, or
            under ``point_mean`` means of unit point embeddings); zero rows where no point falls.
        point_count: (M,) int64 points of each superpoint in this batch.
        k: (M, C) unit superpixel embeddings, or None when no objective uses the 2D side.
        pixel_count: (M,) int64 pixels of each superpixel.
        sample_index: (M,) int64 sample of each row.
        superpixel_offsets: (B+1,) int64, as in `FrameBatch`.
    """

    q: Tensor
    point_count: Tensor
    k: Tensor | None
    pixel_count: Tensor
    sample_index: Tensor
    superpixel_offsets: Tensor

    @property
    def valid(self) -> Tensor:
        """(M,) bool rows with at least one point and one pixel (usable in a 2D-3D pair)."""
        return (self.point_count > 0) & (self.pixel_count > 0)


@dataclass(eq=False)
class StepEmbeddings:
    """Everything the objectives read: frames at t, t - dt, t + dt and the dense superpoints at t.

    Attributes:
        current, prev, next: per frame; prev/next None when the batch has no temporal frames.
        dense_q: (M_t, C) superpoint embeddings of the dense cloud (normalised as q), or None.
        dense_point_count: (M_t,) int64 dense points per superpoint, or None.
    """

    current: FrameEmbeddings
    prev: FrameEmbeddings | None
    next: FrameEmbeddings | None
    dense_q: Tensor | None
    dense_point_count: Tensor | None

    def frames(self) -> list[FrameEmbeddings]:
        """The frames present, t first."""
        return [f for f in (self.current, self.prev, self.next) if f is not None]


def scaled_architecture(name: str, width_scale: float) -> MinkUNetConfig:
    """The MinkUNet layout of backbone ``name`` with every width multiplied by ``width_scale``."""
    base = BACKBONES[name]
    if width_scale == 1.0:
        return base
    scale = lambda width: max(1, round(width * width_scale))  # noqa: E731
    return dataclasses.replace(base, planes=tuple(scale(p) for p in base.planes), init_dim=scale(base.init_dim))


class PretrainModel(nn.Module):
    """Backbone + point head + image head.

    Args:
        architecture: the backbone layout (`scaled_architecture`).
        in_channels: per-point input feature width (the loader's feature columns).
        feature_dim: E, the teacher feature width.
        embed_dim: C.
        voxel: the voxel grid.
        use_image: compute the 2D embeddings (some objective needs them).
        use_dense: run the dense cloud (dense-to-sparse objective on).
        normalize: ``loss.normalize`` of the point head (``"point_mean"``, ``"point_mean_renorm"``
            or ``"mean_renorm"``).
        neighbours: ``loss.temporal_neighbours``: ``"both"``, or ``"prev"`` / ``"next"`` to leave the
            other neighbour frame of the batch out of the step (it never reaches the backbone, so it
            does not enter the BatchNorm statistics either).
    """

    def __init__(
        self,
        architecture: MinkUNetConfig,
        *,
        in_channels: int,
        feature_dim: int,
        embed_dim: int,
        voxel: VoxelSpec,
        use_image: bool,
        use_dense: bool,
        normalize: str = "point_mean",
        neighbours: str = "both",
    ) -> None:
        super().__init__()
        self.backbone = MinkUNet(architecture, in_channels)
        self.point_head = PointHead(self.backbone.out_channels, embed_dim, normalize)
        self.image_head = ImageHead(feature_dim, embed_dim)
        self.in_channels = in_channels
        self.voxel = voxel
        self.use_image = use_image
        self.use_dense = use_dense
        self.neighbours = neighbours

    def forward(self, batch: TripletBatch) -> StepEmbeddings:
        """All embeddings of one step."""
        clouds = self.clouds(batch)
        vox = self.voxelize(clouds)
        point_features = self.point_features(vox)
        return self.embed(batch, clouds, point_features)

    def clouds(self, batch: TripletBatch) -> list[CloudBatch]:
        """The clouds of one step in a fixed order: sparse t, [sparse t - dt, sparse t + dt], [dense t]."""
        out = [frame.sparse for _, frame in _frames(batch, self.neighbours)]
        if self.use_dense:
            if batch.current.dense is None:
                raise TrainerError(
                    "the dense-to-sparse loss is on but the batch has no dense cloud; set data.dense=true"
                )
            out.append(batch.current.dense)
        return out

    def voxelize(self, clouds: list[CloudBatch]) -> Voxelized:
        """Voxelise every cloud of the step as one batch (cloud c's samples follow cloud c-1's)."""
        xyz = torch.cat([c.xyz for c in clouds])
        features = torch.cat([self._input_features(c) for c in clouds])
        parts, start = [clouds[0].offsets[:1]], 0
        for c in clouds:
            parts.append(c.offsets[1:] + start)
            start += int(c.xyz.shape[0])
        return voxelize(xyz, features, torch.cat(parts), self.voxel)

    def point_features(self, vox: Voxelized) -> Tensor:
        """(N_all, D) backbone features of every point of the step, in the order of `voxelize`."""
        return self.backbone.point_features(vox.to_sparse(), vox.inverse)

    def embed(self, batch: TripletBatch, clouds: list[CloudBatch], point_features: Tensor) -> StepEmbeddings:
        """Pool per superpoint, apply both heads and normalise."""
        slices = _split_rows(point_features, [int(c.xyz.shape[0]) for c in clouds])
        embedded = {name: self._embed_frame(f, slices[i]) for i, (name, f) in enumerate(_frames(batch, self.neighbours))}
        dense_q = dense_count = None
        if self.use_dense:
            current = batch.current
            dense = clouds[-1]
            dense_q, dense_count = self.point_head(slices[-1], dense.superpoint, int(current.pooled.shape[0]))
        return StepEmbeddings(embedded["current"], embedded.get("prev"), embedded.get("next"), dense_q, dense_count)

    def _embed_frame(self, frame: FrameBatch, point_features: Tensor) -> FrameEmbeddings:
        num = int(frame.pooled.shape[0])
        q, counts = self.point_head(point_features, frame.sparse.superpoint, num)
        k = self.image_head(frame.pooled) if self.use_image else None
        sizes = torch.diff(frame.superpixel_offsets)
        sample_index = torch.repeat_interleave(torch.arange(sizes.numel(), device=sizes.device), sizes)
        return FrameEmbeddings(q, counts, k, frame.pixel_count, sample_index, frame.superpixel_offsets)

    def _input_features(self, cloud: CloudBatch) -> Tensor:
        if cloud.features.shape[1] != self.in_channels:
            raise TrainerError(
                f"a cloud has {cloud.features.shape[1]} feature columns but the backbone takes {self.in_channels}; "
                "the loader's feature layout changed since this model was built: start a new run"
            )
        return cloud.features


def _frames(batch: TripletBatch, neighbours: str = "both") -> list[tuple[str, FrameBatch]]:
    """(name, frame) of the batch's frames the step uses, t first: t, then t - dt and t + dt where
    present and picked by ``neighbours``."""
    picked = {"current": batch.current, "prev": batch.prev if neighbours in ("both", "prev") else None,
              "next": batch.next if neighbours in ("both", "next") else None}
    return [(name, frame) for name, frame in picked.items() if frame is not None]


def _split_rows(x: Tensor, sizes: list[int]) -> list[Tensor]:
    return list(torch.split(x, sizes, dim=0))
