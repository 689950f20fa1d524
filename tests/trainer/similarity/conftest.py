"""One tiny shard folder and backbone for the similarity tests (read-only)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.trainer.data.data_fixtures import Fixture, write_fixture
from tests.trainer.downstream.test_downstream_train import export_backbone_file

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def shards(tmp_path_factory: pytest.TempPathFactory) -> tuple[Fixture, Path]:
    """2 samples of up to 40 points (pairs: the first 3 points, camera 0, 64x64 images) and a backbone.pt."""
    root = tmp_path_factory.mktemp("similarity")
    fixture = write_fixture(root / "out", np.random.default_rng(3), shard_sizes=(2,), max_points=40)
    export_backbone_file(root / "backbone.pt")
    return fixture, root / "backbone.pt"
