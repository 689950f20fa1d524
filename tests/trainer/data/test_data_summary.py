"""`describe_data`, and the loader on `write_synthetic_output` (the schemas' own test output)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import torch

from data_fixtures import write_fixture
from superflow.synth.random_shards import write_synthetic_output
from superflow.trainer.data.config import AugmentConfig, DataConfig
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import DataSummary, describe_data

torch.set_num_threads(1)


def test_describe_slic(tmp_path: Path) -> None:
    write_fixture(tmp_path, np.random.default_rng(6), shard_sizes=(2, 3), feature_dim=6, sweeps=2,
                  quarantined=1)
    assert describe_data(tmp_path) == DataSummary(
        num_samples=5, num_shards=2, num_quarantined=1, feature_dim=6, superpixel_backend="slic",
        teacher="demo-random-init", semantic=False, superpixels_per_sample=None, num_sweeps=2,
    )


def test_describe_semantic(tmp_path: Path) -> None:
    write_fixture(tmp_path, np.random.default_rng(7), shard_sizes=(3,), semantic_classes=4)
    summary = describe_data(tmp_path)
    assert summary.semantic and summary.superpixels_per_sample == 4
    assert summary.superpixel_backend == "semantic"


def test_loader_reads_write_synthetic_output(tmp_path: Path) -> None:
    out = write_synthetic_output(tmp_path, np.random.default_rng(8), shards=2, samples_per_shard=3)
    config = DataConfig(batch_size=2, num_workers=0, augment=AugmentConfig(scale=False))
    loader = build_loader(tmp_path, config, seed=0)
    batches = list(loader)
    assert len(batches) == len(loader) == 3
    tokens = [t for b in batches for t in b.current.sample_tokens]
    assert Counter(tokens) == Counter(out["frames"]["sample_token"])
    assert describe_data(tmp_path).feature_dim == 8
