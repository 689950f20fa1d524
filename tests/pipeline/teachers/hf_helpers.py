"""Tiny Hugging Face model folders (transformers classes, seeded random weights) and a fake local hub cache."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch
from tests.pipeline.teachers.teacher_helpers import randomise
from transformers import Dinov2Config, Dinov2Model, ResNetConfig, ResNetForImageClassification, ResNetModel

# A 5 x 5 position grid (image_size 70, patch 14), two blocks of width 32: small enough for every test.
TINY_DINOV2 = {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 4, "image_size": 70, "patch_size": 14}
# ResNet-50 widths (our definition's), one bottleneck per stage.
TINY_RESNET = {"depths": [1, 1, 1, 1]}
COMMIT = "0123456789abcdef0123456789abcdef01234567"


def tiny_dinov2(seed: int = 41, **overrides: Any) -> Dinov2Model:
    """A Dinov2Model with every weight seeded random (LayerScale, norms and biases too)."""
    return randomise(Dinov2Model(Dinov2Config(**{**TINY_DINOV2, **overrides})), seed=seed)


def tiny_resnet(seed: int = 42, *, classifier: bool = False) -> torch.nn.Module:
    """A ResNetModel (or ResNetForImageClassification around one) with seeded random weights and BN stats."""
    config = ResNetConfig(**TINY_RESNET, num_labels=5)
    return randomise(ResNetForImageClassification(config) if classifier else ResNetModel(config), seed=seed)


def save_folder(model: Any, folder: Path, **options: Any) -> Path:
    """`save_pretrained` into `folder` (config.json + model.safetensors, or shards with max_shard_size)."""
    model.save_pretrained(str(folder), **options)
    return folder


def dinov2_features(model: Dinov2Model, images: torch.Tensor) -> torch.Tensor:
    """transformers' own DINOv2 output as our teachers give it: final-norm patch tokens, (B, E, h, w)."""
    with torch.no_grad():
        tokens = model(pixel_values=images).last_hidden_state[:, 1:]
    rows, cols = images.shape[2] // 14, images.shape[3] // 14
    return tokens.transpose(1, 2).reshape(images.shape[0], -1, rows, cols)


def cache_snapshot(cache: Path, hub_id: str, folder: Path) -> Path:
    """Lay `folder` out as the local HF cache holds a download of `hub_id`: blobs, a snapshot of links, refs/main."""
    repo = cache / f"models--{hub_id.replace('/', '--')}"
    snapshot = repo / "snapshots" / COMMIT
    snapshot.mkdir(parents=True)
    (repo / "blobs").mkdir()
    for path in sorted(folder.iterdir()):
        blob = repo / "blobs" / f"blob-{path.name}"
        shutil.copy2(path, blob)
        os.symlink(os.path.relpath(blob, snapshot), snapshot / path.name)
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(COMMIT)
    return snapshot
