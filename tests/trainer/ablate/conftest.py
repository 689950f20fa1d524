"""Tiny shards and a tiny grid for the ablation tests; one finished ablation shared by the module tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from superflow.synth.semantic_shards import write_semantic_output

torch.set_num_threads(1)

# A 1/8-width MinkUNet-18: one pretraining epoch is 6 steps (12 samples, batch 2), checkpointed every 2.
PRETRAIN = ["model.backbone=minkunet18", "model.width_scale=0.125", "model.embed_dim=16", "data.batch_size=2",
            "data.num_workers=0", "data.shuffle_buffer=4", "optim.epochs=1", "run.log_every=1",
            "run.checkpoint_every=2", "run.keep_last=3"]
PROBE = ["model.backbone=minkunet18", "model.width_scale=0.125", "model.voxel_size=0.4", "data.batch_size=2",
         "optim.epochs=2", "run.log_every=1"]
SPATIAL_ONLY = ["loss.d2s=false", "data.dense=false", "loss.itl=false", "loss.ctl=false", "data.temporal=false"]


def write_grid(path: Path) -> Path:
    """Three rows: spatial only, every term, every term scored with voting (it shares the second's cells)."""
    grid = {"name": "tiny", "base": {"pretrain": PRETRAIN, "probe": PROBE},
            "rows": [{"name": "spatial", "label": "spatial only", "overrides": SPATIAL_ONLY},
                     {"name": "every", "label": "every term"},
                     {"name": "every-tv", "label": "every term + TV", "voting": True}]}
    path.write_text(yaml.safe_dump(grid), encoding="utf-8")
    return path


@pytest.fixture(scope="session")
def ablate_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 scenes x 6 keyframes, 120 points, 2 sweeps, 6 semantic classes (read-only)."""
    return write_semantic_output(tmp_path_factory.mktemp("ablate_data"), seed=0, shards=2, samples_per_shard=6,
                                 points_per_sample=120, sweeps=2, num_classes=6, feature_dim=16)
