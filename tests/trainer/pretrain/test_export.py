"""Exported backbone: write-then-read round trip, and refusal of other formats and versions."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from superflow.trainer.errors import CheckpointError
from superflow.trainer.pretrain.checkpoint import latest_checkpoint
from superflow.trainer.pretrain.export import BACKBONE_FORMAT, export_backbone, load_backbone
from superflow.trainer.pretrain.loop import pretrain
from superflow.trainer.sparse.voxelize import voxelize
from tests.trainer.pretrain.pretrain_helpers import states_close, tiny_config


@pytest.fixture(scope="module")
def finished_run(semantic_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, torch.nn.Module]:
    run = tmp_path_factory.mktemp("export_run")
    result = pretrain(tiny_config("run.max_steps=2", "model.voxel=cylindrical"), semantic_data, run)
    return run, result.model


def test_round_trip_gives_the_trained_backbone(finished_run: tuple[Path, torch.nn.Module], tmp_path: Path) -> None:
    run, model = finished_run
    backbone, info = load_backbone(run / "backbone.pt")
    assert states_close(backbone.state_dict(), model.backbone.state_dict(), atol=0.0) == []
    assert info.backbone == "minkunet18" and info.architecture.planes == (4, 8, 16, 32, 32, 16, 12, 12)
    assert (info.in_channels, info.out_channels) == (2, 12) and info.voxel.kind == "cylindrical"
    assert info.input_features["columns"] == ["intensity", "time_lag_s"]
    assert info.pretrain["steps"] == 2 and info.pretrain["teacher"] == "demo-random-init"
    assert info.pretrain["superpixel_backend"] == "synthetic-semantic"
    assert info.pretrain["config"]["model"]["voxel"] == "cylindrical"
    # The loaded backbone computes what the trained one computes.
    points = torch.randn(50, 3) * 5
    vox = voxelize(points, torch.rand(50, 2), torch.tensor([0, 50]), info.voxel)
    backbone.eval(), model.backbone.eval()
    with torch.no_grad():
        torch.testing.assert_close(backbone(vox.to_sparse()).features, model.backbone(vox.to_sparse()).features)
    again = export_backbone(latest_checkpoint(run), tmp_path / "again.pt")
    assert states_close(load_backbone(again)[0].state_dict(), backbone.state_dict(), atol=0.0) == []


def test_other_formats_and_versions_are_refused(finished_run: tuple[Path, torch.nn.Module], tmp_path: Path) -> None:
    run, _ = finished_run
    with pytest.raises(CheckpointError, match="export it with export_backbone"):
        load_backbone(latest_checkpoint(run))
    record = torch.load(run / "backbone.pt", weights_only=True)
    assert record["format"] == BACKBONE_FORMAT and record["format_version"] == 1
    torch.save({**record, "format_version": 2}, tmp_path / "v2.pt")
    with pytest.raises(CheckpointError, match="version 2"):
        load_backbone(tmp_path / "v2.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_backbone(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="no exported backbone"):
        load_backbone(tmp_path / "missing.pt")
