"""Fixtures of the CUDA tests (all skipped without a GPU; see cuda_helpers.NEEDS_CUDA)."""

from __future__ import annotations

import os
from pathlib import Path

# cuBLAS reads this when it first starts: with it, matmuls are deterministic under
# torch.use_deterministic_algorithms (the exact-resume test). Harmless on a CPU-only machine.
os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")

import pytest  # noqa: E402

from superflow.synth.semantic_shards import write_semantic_output  # noqa: E402


@pytest.fixture(scope="session")
def cuda_semantic_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 scenes x 6 keyframes, 400 points each, 2 sweeps, 6 semantic classes, E = 16."""
    root = tmp_path_factory.mktemp("cuda_semantic_data")
    return write_semantic_output(root, seed=0, shards=2, samples_per_shard=6, points_per_sample=400,
                                 sweeps=2, num_classes=6, feature_dim=16)
