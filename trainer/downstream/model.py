"""The segmentation network of linear probing and fine-tuning: a MinkUNet backbone plus a linear head.

The head is one ``nn.Linear(out_channels, C)`` over the C real classes (label ids 1..C; the ignore id
0 gets no logit, so a prediction is never "ignore"): logit column j is class j + 1. It is applied to the
voxel features and the logits are gathered back to every point through the voxelisation inverse index,
which equals applying it to the per-point features (``backbone.point_features``) but runs once per voxel.

With ``model.head_norm`` (default) an affine-free BatchNorm standardises the features before the
linear layer, as MAE's linear probing does: still a linear probe (a fixed affine map at inference), but
one whose learning speed does not depend on the backbone's feature scale. Why it matters here: a
random-init MinkUNet in eval mode normalises with its initial running statistics (mean 0, variance
1), so its output features are ~100x smaller than a pretrained one's (std 0.008 vs 0.6 measured on the
synthetic world), and a plain linear head at lr 0.01 barely moves off the majority class in a short run:
the comparison would then measure feature scale, not representation quality. The norm is part of the
head: it is trained (its statistics updated) in both modes, and never touches the backbone.

Input features follow the pretraining export (`trainer.pretrain.export`): column 0 the stored
reflectance times ``intensity_scale``, column 1 the time lag (0: a single scan).

Frozen backbone (linear probing): ``requires_grad`` off, run under ``torch.no_grad`` and kept in eval
mode, BatchNorm included, whatever ``.train()`` is called on the model: `SegmentationModel.train`
re-asserts eval mode on the backbone after every call. A peer's linear probing calls ``train()`` every
epoch on its "frozen" backbone, so its BatchNorm running statistics drift to the downstream data.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from superflow.trainer.data.arrays import NUM_POINT_FEATURES
from superflow.trainer.downstream.config import RANDOM_INIT, SegModelConfig
from superflow.trainer.errors import CheckpointError
from superflow.trainer.models.minkunet import MinkUNet
from superflow.trainer.pretrain.export import load_backbone
from superflow.trainer.pretrain.model import scaled_architecture
from superflow.trainer.sparse.voxelize import VoxelSpec, Voxelized, voxelize

logger = logging.getLogger(__name__)

DEMO_TEACHER = "demo-random-init"


@dataclass(frozen=True)
class InitRecord:
    """Where the backbone's weights came from.

    Attributes:
        kind: ``"random"`` or ``"pretrained"``.
        path: the exported backbone file (None for random).
        backbone: the backbone name.
        teacher, superpixel_backend, pretrain_steps: from the pretraining record (None for random).
    """

    kind: str
    path: str | None
    backbone: str
    teacher: str | None = None
    superpixel_backend: str | None = None
    pretrain_steps: int | None = None

    @property
    def demo_teacher(self) -> bool:
        """Pretrained against the random-init demo teacher (a smoke test, not a result)."""
        return self.teacher == DEMO_TEACHER


class SegmentationModel(nn.Module):
    """Backbone + linear head; ``forward`` gives per-point logits of the C real classes.

    Args:
        backbone: a MinkUNet taking `NUM_POINT_FEATURES` input columns.
        num_classes: C.
        voxel: the voxel grid (the one the backbone was pretrained on).
        intensity_scale: factor applied to the stored reflectance.
        frozen: linear probing (see the module docstring).
        head_norm: standardise the head's input with an affine-free BatchNorm (module docstring).
    """

    def __init__(self, backbone: MinkUNet, num_classes: int, *, voxel: VoxelSpec, intensity_scale: float,
                 frozen: bool, head_norm: bool = True) -> None:
        super().__init__()
        self.backbone = backbone
        linear = nn.Linear(backbone.out_channels, num_classes)
        self.head = nn.Sequential(nn.BatchNorm1d(backbone.out_channels, affine=False), linear) if head_norm else linear
        self.head_norm = head_norm
        self.voxel = voxel
        self.intensity_scale = intensity_scale
        self.frozen = frozen
        if frozen:
            self.backbone.requires_grad_(False)
        self.train(self.training)

    def train(self, mode: bool = True) -> SegmentationModel:
        """Set train/eval mode; a frozen backbone stays in eval mode (its BatchNorm statistics fixed)."""
        super().train(mode)
        if self.frozen:
            self.backbone.eval()
        return self

    def voxelize(self, xyz: Tensor, intensity: Tensor, offsets: Tensor) -> Voxelized:
        """Voxelise a batch: (N, 3) float LiDAR-frame points, (N,) stored reflectance, (B + 1,) offsets."""
        features = torch.zeros((xyz.shape[0], NUM_POINT_FEATURES), dtype=torch.float32, device=xyz.device)
        features[:, 0] = intensity.float() * self.intensity_scale
        return voxelize(xyz.float(), features, offsets, self.voxel)

    def voxel_features(self, vox: Voxelized) -> Tensor:
        """(M, out_channels) backbone features of every voxel (no graph for a frozen backbone)."""
        if self.frozen:
            with torch.no_grad():
                return self.backbone(vox.to_sparse()).features
        return self.backbone(vox.to_sparse()).features

    def forward(self, xyz: Tensor, intensity: Tensor, offsets: Tensor) -> Tensor:
        """(N, C) logits of every point of the batch (column j = class j + 1)."""
        vox = self.voxelize(xyz, intensity, offsets)
        return self.head(self.voxel_features(vox))[vox.inverse]

    def trainable_groups(self, head_lr: float, backbone_lr: float) -> list[dict[str, object]]:
        """AdamW parameter groups: the head at ``head_lr``, the backbone at ``backbone_lr`` unless frozen."""
        groups: list[dict[str, object]] = [{"params": list(self.head.parameters()), "lr": head_lr, "name": "head"}]
        if not self.frozen:
            groups.append({"params": list(self.backbone.parameters()), "lr": backbone_lr, "name": "backbone"})
        return groups


def set_bn_momentum(module: nn.Module, momentum: float) -> int:
    """Set every BatchNorm's momentum (torch convention); returns how many were set."""
    count = 0
    for child in module.modules():
        if isinstance(child, nn.modules.batchnorm._BatchNorm):
            child.momentum = momentum
            count += 1
    return count


def build_backbone_from_init(init: str | Path, model: SegModelConfig) -> tuple[MinkUNet, VoxelSpec, float | None, InitRecord]:
    """The backbone, its voxel grid, its recorded intensity scale (None: random) and where it came from.

    Args:
        init: ``"random"`` (a fresh ``model.backbone`` at ``model.width_scale``; seed torch first), or the
            path of an exported backbone (``<pretrain run>/backbone.pt``).
        model: the ``model`` section (used for ``"random"`` only).
    """
    if str(init) == RANDOM_INIT:
        backbone = MinkUNet(scaled_architecture(model.backbone, model.width_scale), NUM_POINT_FEATURES)
        record = InitRecord(kind="random", path=None, backbone=model.backbone)
        return backbone, model.voxel_spec(), None, record
    path = Path(init)
    if path.is_dir():
        path = path / "backbone.pt"  # a pretraining run folder
    backbone, info = load_backbone(path)
    if info.in_channels != NUM_POINT_FEATURES:
        raise CheckpointError(
            f"{path}: the backbone takes {info.in_channels} input columns, downstream feeds {NUM_POINT_FEATURES} "
            f"({info.input_features.get('columns')}); re-export it with this SuperFlow version"
        )
    record = InitRecord(
        kind="pretrained", path=str(path), backbone=info.backbone, teacher=str(info.pretrain.get("teacher")),
        superpixel_backend=str(info.pretrain.get("superpixel_backend")), pretrain_steps=int(info.pretrain.get("steps", 0)),
    )
    if record.demo_teacher:
        logger.warning("%s was pretrained against the random-init demo teacher: a smoke test, not a result", path)
    return backbone, info.voxel, float(info.input_features["intensity_scale"]), record
