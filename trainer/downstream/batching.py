"""Scans -> batches -> (logits, targets): the two ways a downstream training step gets its predictions.

Batching follows the project's one convention (`superflow.trainer.sparse`): B scans concatenated along
dim 0 with ``(B + 1,)`` int64 offsets. Targets are ``label - 1`` (class j + 1 is logit column j) with
-1 for the ignore label 0.

* `LiveForward`: read, augment (rotation about z, x/y flips, scaling: `trainer.data.augment`),
  voxelise and run backbone + head on every step: fine-tuning, and linear probing with augmentation.
* `CachedForward`: linear probing without augmentation. The frozen eval-mode backbone is a fixed
  function of the scan, so its voxel features are computed once per scan (first use) and only the head
  runs afterwards; the logits are identical to `LiveForward`'s.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from superflow.trainer.data.augment import sample_aug_from_lidar, transform_points
from superflow.trainer.data.config import AugmentConfig
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import Scan, ScanReader
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

IGNORE_TARGET = -1


@dataclass(eq=False)
class ScanBatch:
    """B scans, concatenated.

    Attributes:
        tokens: the B scan tokens.
        xyz: (N, 3) float32, each scan in its own (augmented) LiDAR frame.
        intensity: (N,) float32 stored reflectance.
        label: (N,) int64 class id 1..C, 0 = ignore.
        offsets: (B + 1,) int64.
    """

    tokens: list[str]
    xyz: Tensor
    intensity: Tensor
    label: Tensor
    offsets: Tensor

    def to(self, device: torch.device) -> ScanBatch:
        """The batch on ``device``."""
        return ScanBatch(self.tokens, self.xyz.to(device), self.intensity.to(device), self.label.to(device),
                         self.offsets.to(device))

    @property
    def targets(self) -> Tensor:
        """(N,) int64 head targets: label - 1, and `IGNORE_TARGET` for label 0."""
        return self.label - 1


def collate_scans(scans: Sequence[Scan], *, augment: AugmentConfig | None = None,
                  rng: np.random.Generator | None = None) -> ScanBatch:
    """Concatenate scans, each moved by its own random augmentation when ``augment`` is on."""
    if not scans:
        raise TrainerError("collate_scans got no scan")
    xyz = []
    for scan in scans:
        if augment is not None and augment.enabled:
            if rng is None:
                raise TrainerError("augmentation needs a numpy Generator (rng)")
            xyz.append(transform_points(sample_aug_from_lidar(augment, rng), scan.xyz))
        else:
            xyz.append(scan.xyz)
    sizes = [len(scan.label) for scan in scans]
    return ScanBatch(
        tokens=[scan.token for scan in scans],
        xyz=torch.from_numpy(np.concatenate(xyz).astype(np.float32, copy=False)),
        intensity=torch.from_numpy(np.concatenate([scan.intensity for scan in scans])),
        label=torch.from_numpy(np.concatenate([scan.label for scan in scans]).astype(np.int64)),
        offsets=torch.tensor(np.concatenate([[0], np.cumsum(sizes)]), dtype=torch.int64),
    )


class LiveForward:
    """Read, augment, voxelise and run the whole model on every call."""

    def __init__(self, model: SegmentationModel, reader: ScanReader, augment: AugmentConfig, device: torch.device) -> None:
        self.model, self.reader, self.augment, self.device = model, reader, augment, device

    def __call__(self, tokens: Sequence[str], rng: np.random.Generator) -> tuple[Tensor, Tensor]:
        """(N, C) logits and (N,) targets of the scans ``tokens``."""
        batch = collate_scans([self.reader.read(t) for t in tokens], augment=self.augment, rng=rng).to(self.device)
        return self.model(batch.xyz, batch.intensity, batch.offsets), batch.targets


@dataclass(eq=False)
class _CachedScan:
    features: Tensor  # (M, D) frozen backbone voxel features
    inverse: Tensor  # (N,) voxel row of each point
    targets: Tensor  # (N,)


class CachedForward:
    """Frozen backbone features computed once per scan, then the head alone (linear probing only)."""

    def __init__(self, model: SegmentationModel, reader: ScanReader, device: torch.device) -> None:
        if not model.frozen:
            raise TrainerError("CachedForward needs a frozen backbone (linear probing)")
        self.model, self.reader, self.device = model, reader, device
        self._cache: dict[str, _CachedScan] = {}

    def _features(self, token: str) -> _CachedScan:
        cached = self._cache.get(token)
        if cached is None:
            batch = collate_scans([self.reader.read(token)]).to(self.device)
            vox = self.model.voxelize(batch.xyz, batch.intensity, batch.offsets)
            cached = _CachedScan(self.model.voxel_features(vox), vox.inverse, batch.targets)
            self._cache[token] = cached
        return cached

    def __call__(self, tokens: Sequence[str], rng: np.random.Generator) -> tuple[Tensor, Tensor]:
        """(N, C) logits and (N,) targets of the scans ``tokens`` (``rng`` unused: no augmentation)."""
        parts = [self._features(t) for t in tokens]
        logits = [self.model.head(p.features)[p.inverse] for p in parts]
        return torch.cat(logits), torch.cat([p.targets for p in parts])
