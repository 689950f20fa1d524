"""Linear probing keeps the backbone frozen (weights and BatchNorm statistics); fine-tuning learns."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.data.arrays import NUM_POINT_FEATURES
from superflow.trainer.downstream.batching import CachedForward, LiveForward
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.config import DownstreamConfig
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import train_downstream
from superflow.trainer.errors import CheckpointError
from superflow.trainer.models.minkunet import MinkUNet
from superflow.trainer.pretrain.export import BACKBONE_FORMAT, BACKBONE_VERSION, INPUT_COLUMNS, save_backbone
from superflow.trainer.pretrain.model import scaled_architecture
from superflow.trainer.sparse.voxelize import VoxelSpec
from tests.trained_checks import TrainedCheck, assert_checks, loss_falls
from tests.trainer.downstream.helpers import NO_AUGMENT, tiny_config, write_scans_folder


def export_backbone_file(path: Path, *, seed: int = 0) -> dict[str, torch.Tensor]:
    """A backbone.pt of a tiny MinkUNet-18 with non-trivial BatchNorm statistics; returns its state."""
    torch.manual_seed(seed)
    backbone = MinkUNet(scaled_architecture("minkunet18", 0.125), NUM_POINT_FEATURES)
    for module in backbone.modules():
        if isinstance(module, torch.nn.BatchNorm1d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
            module.num_batches_tracked.fill_(7)
    arch = backbone.config
    save_backbone({
        "format": BACKBONE_FORMAT, "format_version": BACKBONE_VERSION, "backbone": "minkunet18",
        "architecture": {"block": arch.block, "layers": list(arch.layers), "planes": list(arch.planes),
                         "init_dim": arch.init_dim},
        "in_channels": NUM_POINT_FEATURES, "out_channels": backbone.out_channels,
        "input_features": {"columns": list(INPUT_COLUMNS), "intensity_scale": 1.0 / 255.0},
        "voxel": {"kind": "cubic", "size": [0.4, 0.4, 0.4]}, "state_dict": backbone.state_dict(),
        "pretrain": {"config": {}, "steps": 3, "teacher": "demo-random-init", "superpixel_backend": "synthetic_gt"},
    }, path)
    return {k: v.clone() for k, v in backbone.state_dict().items()}


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_linear_probe_freezes_weights_and_batchnorm_statistics(scans_dir: Path, tmp_path: Path) -> None:
    before = export_backbone_file(tmp_path / "backbone.pt")
    # Live forward with augmentation on: the backbone runs on new inputs every step.
    config = tiny_config("optim.epochs=3")
    result = train_downstream(config, scans_dir, tmp_path / "lp", mode="linear_probe", init=tmp_path / "backbone.pt")
    assert result.steps == 6 and result.init.kind == "pretrained" and result.init.demo_teacher
    model, info = load_segmentation(result.model_path)
    after = model.backbone.state_dict()
    running = [k for k in before if "running_" in k or "num_batches" in k]
    assert running and all(torch.equal(before[k], after[k]) for k in running), "BatchNorm statistics drifted"
    assert all(torch.equal(before[k], after[k]) for k in before), "frozen weights changed"
    assert info.mode == "linear_probe" and info.steps == 6
    rows = _rows(tmp_path / "lp")
    assert len(rows) == 6 and rows[0]["lr_backbone"] == ""  # no backbone group at all


def test_train_keeps_a_frozen_backbone_in_eval_mode() -> None:
    backbone = MinkUNet(scaled_architecture("minkunet18", 0.125), NUM_POINT_FEATURES)
    model = SegmentationModel(backbone, 3, voxel=VoxelSpec.cubic(0.4), intensity_scale=1.0, frozen=True)
    for _ in range(2):
        model.train()
        assert model.training and model.head.training
        assert not any(m.training for m in model.backbone.modules())
        assert not any(p.requires_grad for p in model.backbone.parameters())
    model.eval()
    assert not model.training


def test_cached_features_give_the_live_logits(scans_dir: Path, tmp_path: Path) -> None:
    export_backbone_file(tmp_path / "backbone.pt")
    from superflow.trainer.downstream.train import build_model

    index = load_scan_index(scans_dir)
    model, _ = build_model(tiny_config(*NO_AUGMENT), "linear_probe", tmp_path / "backbone.pt", 3)
    model.eval()  # head statistics fixed too, so both paths compute the same function
    reader = ScanReader(index)
    tokens = [index.scans[0].token, index.scans[1].token]
    config = DownstreamConfig().data.augment.off()
    rng = np.random.default_rng(0)
    live, live_targets = LiveForward(model, reader, config, torch.device("cpu"))(tokens, rng)
    cached, cached_targets = CachedForward(model, reader, torch.device("cpu"))(tokens, rng)
    torch.testing.assert_close(cached, live, atol=1e-5, rtol=1e-5)
    assert torch.equal(cached_targets, live_targets) and int((live_targets == -1).sum()) > 0


# A trained figure, so its bound must hold on any CPU (issue 16). Last/first epoch loss, measured over
# seeds 0-5 (backbone and run): 0.25-0.39 after 24 epochs (12 gave 0.58-0.69, too near the bound); the
# kernel x thread matrix moves seed 0's by < 0.01 (benchmarks/trained_tests_matrix.py).
FINETUNE_FALL = 0.7
FINETUNE = ("optim.epochs=24", *NO_AUGMENT)


def finetune_checks(scans: Path, workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """Fine-tune a `export_backbone_file` backbone in ``workdir / "ft"``; its falling loss as a check."""
    export_backbone_file(workdir / "backbone.pt", seed=seed)
    train_downstream(tiny_config(*FINETUNE, f"run.seed={seed}"), scans, workdir / "ft", mode="finetune",
                     init=workdir / "backbone.pt")
    return loss_falls(_rows(workdir / "ft"), ("total",), FINETUNE_FALL)


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """The figures this module's tests assert, for `benchmarks/trained_tests_matrix.py`."""
    return finetune_checks(write_scans_folder(workdir / "scans"), workdir, seed)


def test_finetune_lowers_the_loss_and_moves_the_backbone(scans_dir: Path, tmp_path: Path) -> None:
    checks = finetune_checks(scans_dir, tmp_path)
    before = torch.load(tmp_path / "backbone.pt", weights_only=True)["state_dict"]
    rows = _rows(tmp_path / "ft")
    assert len(rows) == 48 and rows[0]["loss_lovasz"] != ""  # CE + Lovasz when fine-tuning
    assert_checks(checks)
    model, info = load_segmentation(tmp_path / "ft")
    assert info.mode == "finetune" and not model.frozen
    after = model.backbone.state_dict()
    assert not torch.equal(before["stem.conv.weight"], after["stem.conv.weight"])
    assert not torch.equal(before["stem.bn.running_mean"], after["stem.bn.running_mean"])
    assert float(rows[0]["lr_backbone"]) < float(rows[0]["lr_head"])  # 0.001 vs 0.01 at their peaks


def test_finetune_sets_batchnorm_momentum(tmp_path: Path) -> None:
    from superflow.trainer.downstream.train import build_model

    export_backbone_file(tmp_path / "backbone.pt")
    model, _ = build_model(tiny_config(), "finetune", tmp_path / "backbone.pt", 3)
    moments = {m.momentum for m in model.backbone.modules() if isinstance(m, torch.nn.BatchNorm1d)}
    assert moments == {0.02}


def test_random_init_builds_the_configured_architecture(scans_dir: Path, tmp_path: Path) -> None:
    config = tiny_config("run.max_steps=1", "model.width_scale=0.25")
    result = train_downstream(config, scans_dir, tmp_path / "rand", mode="linear_probe", init="random")
    model, info = load_segmentation(result.model_path)
    assert info.init.kind == "random" and info.backbone == "minkunet18"
    assert model.backbone.config == scaled_architecture("minkunet18", 0.25)
    assert model.voxel == VoxelSpec.cubic(0.4)


def test_refusals(scans_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="augmentation"):
        train_downstream(tiny_config("run.cache_features=true"), scans_dir, tmp_path / "a", mode="linear_probe",
                         init="random")
    with pytest.raises(ConfigError, match="linear-probe only"):
        train_downstream(tiny_config("run.cache_features=true", *NO_AUGMENT), scans_dir, tmp_path / "b",
                         mode="finetune", init="random")
    train_downstream(tiny_config("run.max_steps=1"), scans_dir, tmp_path / "c", mode="linear_probe", init="random")
    with pytest.raises(CheckpointError, match="already holds model.pt"):
        train_downstream(tiny_config("run.max_steps=1"), scans_dir, tmp_path / "c", mode="linear_probe", init="random")
    with pytest.raises(CheckpointError, match="no exported backbone"):
        train_downstream(tiny_config(), scans_dir, tmp_path / "d", mode="linear_probe", init=tmp_path / "none.pt")
