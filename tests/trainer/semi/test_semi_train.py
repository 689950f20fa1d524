"""A short LaserMix run on tiny scans: model.pt (the teacher) and metrics.csv, exact resume, refusals."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import pytest
import torch

from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.config import SemiConfig
from superflow.trainer.downstream.evaluate import evaluate_model
from superflow.trainer.errors import CheckpointError
from superflow.trainer.eval.portions import read_portion_file
from superflow.trainer.pretrain.checkpoint import list_checkpoints
from superflow.trainer.semi.checkpoint import load_semi_checkpoint
from superflow.trainer.semi.train import SEMI_COLUMNS, batch_tokens, train_semi
from tests.trainer.downstream.helpers import TINY

# 3 training scans (scene-0000): a 0.01 fraction labels 1 (never empty), leaving 2 unlabelled; 1 step per epoch at batch 2.
SEMI = (*TINY, "data.fraction=0.01", "optim.epochs=4", "semi.pitch_deg=[-30,10]", "semi.pseudo_threshold=0.5",
        "semi.mt_weight=100", "semi.lovasz_weight=1", "semi.checkpoint_every=2", "semi.num_areas=[2,3]")
LASERMIX_BY_DATASET = tuple(o for o in SEMI if not o.startswith("semi.lovasz_weight"))


def _config(*overrides: str) -> SemiConfig:
    return resolve_config(SemiConfig, None, [*SEMI, *overrides])


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_batch_tokens_cover_unlabelled_once_per_epoch_and_cycle_labelled() -> None:
    lab, unl = ["L0", "L1", "L2"], [f"U{i}" for i in range(5)]
    epoch = [batch_tokens(lab, unl, step=s, batch=2, seed=0) for s in range(3)]
    assert sorted(t for _, u in epoch for t in u) == unl  # 3 steps of 2, 2, 1
    labelled = [t for l, _ in epoch for t in l]
    assert len(labelled) == 5 and sorted(labelled[:3]) == lab  # one full cycle first
    assert batch_tokens(lab, unl, step=4, batch=2, seed=0) == batch_tokens(lab, unl, step=4, batch=2, seed=0)


@pytest.mark.slow
def test_semi_run_writes_teacher_model_and_metrics(scans_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "semi"
    result = train_semi(_config(), scans_dir, run, init="random")
    assert result.steps == 4
    # The fine-tuning portion (the stride rule's 1% of this non-nuScenes folder) was written and used.
    portion = read_portion_file(scans_dir / "portions" / "1pct.txt")
    assert [r.token for r in result.selection.train] == list(portion.tokens) == ["scan-00-00"]
    assert read_portion_file(run / "portion.txt").tokens == portion.tokens
    assert result.selection.fraction == pytest.approx(0.01)
    rows = _rows(run)
    assert tuple(rows[0]) == SEMI_COLUMNS and [int(r["step"]) for r in rows] == [1, 2, 3, 4]
    for row in rows:
        for key in ("loss_sup_ce", "loss_sup_lovasz", "loss_mix_ce", "loss_mix_lovasz", "loss_mt", "loss_total"):
            assert float(row[key]) >= 0.0
        assert 0.0 <= float(row["pseudo_kept"]) <= 1.0
    # model.pt holds the teacher, which the step-2 checkpoint shows differs from the student
    model, info = load_segmentation(run)
    assert info.mode == "semi" and info.data["num_unlabelled_scans"] == 2 and info.data["num_train_scans"] == 1
    state = load_semi_checkpoint(list_checkpoints(run)[-1])
    assert not torch.equal(state["teacher"]["head.1.weight"], state["student"]["head.1.weight"])
    # `evaluate` works unchanged on it
    evaluated = evaluate_model(run, scans_dir, voting=False, device="cpu")
    assert 0.0 <= evaluated.miou <= 1.0


@pytest.mark.slow
def test_resume_continues_exactly(scans_dir: Path, tmp_path: Path) -> None:
    whole = train_semi(_config(), scans_dir, tmp_path / "whole", init="random")
    part = tmp_path / "part"
    train_semi(_config("run.max_steps=3"), scans_dir, part, init="random")  # checkpoint at 2, model at 3
    (part / "model.pt").unlink()  # as if killed after step 3
    with pytest.raises(CheckpointError, match="--resume"):
        train_semi(_config(), scans_dir, part, init="random")
    resumed = train_semi(_config(), scans_dir, part, init="random", resume=True)
    assert resumed.steps == whole.steps == 4
    a, _ = load_segmentation(whole.model_path)
    b, _ = load_segmentation(resumed.model_path)
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.allclose(x.float(), y.float(), atol=1e-6), name
    assert [r["step"] for r in _rows(part)] == ["1", "2", "3", "4"]
    assert [r["loss_total"] for r in _rows(part)] == [r["loss_total"] for r in _rows(tmp_path / "whole")]
    with pytest.raises(CheckpointError, match="model.pt"):
        train_semi(_config(), scans_dir, part, init="random", resume=True)


def test_semi_refuses_a_fully_labelled_split_and_a_changed_config(scans_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unlabelled"):
        train_semi(_config("data.fraction=1.0"), scans_dir, tmp_path / "full", init="random")
    part = tmp_path / "part"
    train_semi(_config("run.max_steps=2", "semi.checkpoint_every=1"), scans_dir, part, init="random")
    (part / "model.pt").unlink()
    with pytest.raises(CheckpointError, match="semi"):
        train_semi(_config("semi.mt_weight=5"), scans_dir, part, init="random", resume=True)


@pytest.mark.parametrize(("dataset", "lovasz_weight"), [("nuscenes/v1.0-mini", 2.0), ("semantickitti", 0.0)])
def test_run_takes_the_datasets_lovasz_weight(scans_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              dataset: str, lovasz_weight: float) -> None:
    from superflow.trainer.semi import train as semi_train

    real = semi_train.load_scan_index
    monkeypatch.setattr(semi_train, "load_scan_index", lambda root: dataclasses.replace(real(root), dataset=dataset))
    run = tmp_path / "run"
    train_semi(resolve_config(SemiConfig, None, [*LASERMIX_BY_DATASET, "run.max_steps=2"]), scans_dir, run, init="random")
    for row in _rows(run):
        value = {k: float(v) for k, v in row.items() if v != ""}
        if lovasz_weight == 0:  # CE only: the Lovasz term is not computed (empty cells)
            assert row["loss_sup_lovasz"] == row["loss_mix_lovasz"] == ""
        expected = (value["loss_sup_ce"] + lovasz_weight * value.get("loss_sup_lovasz", 0.0) + value["loss_mix_ce"]
                    + lovasz_weight * value.get("loss_mix_lovasz", 0.0) + 100 * value["loss_mt"])
        assert value["loss_total"] == pytest.approx(expected, rel=1e-4)
        assert lovasz_weight == 0 or value["loss_sup_lovasz"] > 0


def test_semi_refuses_the_finetuning_lovasz_keys(scans_dir: Path, tmp_path: Path) -> None:
    for override in ("loss.lovasz=false", "loss.lovasz_weight=2"):
        with pytest.raises(ConfigError, match="semi.lovasz_weight"):
            train_semi(_config(override), scans_dir, tmp_path / "x", init="random")
    with pytest.raises(ConfigError, match="no supervised loss"):
        train_semi(_config("semi.lovasz_weight=0", "loss.ce_weight=0"), scans_dir, tmp_path / "y", init="random")


def test_unknown_dataset_needs_explicit_lasermix_settings(scans_dir: Path, tmp_path: Path) -> None:
    config = resolve_config(SemiConfig, None, [*TINY, "data.fraction=0.01"])
    with pytest.raises(ConfigError, match="semi.pitch_deg"):
        train_semi(config, scans_dir, tmp_path / "x", init="random")


def test_cli_semi_runs_and_reports_errors(scans_dir: Path, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from superflow.trainer.cli import main

    args = ["semi", "--data", str(scans_dir), "--out", str(tmp_path / "run"), "--init", "random", "--fraction", "0.01",
            *[o for o in SEMI if not o.startswith("data.fraction")], "run.max_steps=1"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert "semi: 1 steps, 1 labelled scans" in result.output and (tmp_path / "run" / "model.pt").is_file()
    again = CliRunner().invoke(main, [*args, "--resume"])
    assert again.exit_code != 0 and "already holds model.pt" in again.output
    cached = CliRunner().invoke(main, [*args[:4], str(tmp_path / "other"), *args[5:], "run.cache_features=true"])
    assert cached.exit_code != 0 and "linear-probe only" in cached.output
