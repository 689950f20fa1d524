"""Session-wide tiny output folders for the pretraining tests (treat them as read-only)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from superflow.synth.random_shards import write_synthetic_output
from tests.trainer.pretrain.pretrain_helpers import write_tiny_semantic

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def semantic_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 scenes x 6 keyframes, 120 points each, 2 sweeps, 6 semantic classes, E = 16."""
    return write_tiny_semantic(tmp_path_factory.mktemp("semantic_data"))


@pytest.fixture(scope="session")
def slic_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The schemas' random class-agnostic (SLIC) output: 2 shards x 4 samples."""
    root = tmp_path_factory.mktemp("slic_data")
    write_synthetic_output(root, np.random.default_rng(0), shards=2, samples_per_shard=4)
    return root
