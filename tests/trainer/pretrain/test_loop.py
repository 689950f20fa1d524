"""The pretraining loop on tiny shards: learning, switches, resume, NaN stop, run-folder rules."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import CheckpointError, NonFiniteLossError
from superflow.trainer.pretrain import step as step_module
from superflow.trainer.pretrain.checkpoint import list_checkpoints, load_checkpoint
from superflow.trainer.pretrain.loop import pretrain
from superflow.trainer.pretrain.metrics_log import COLUMNS
from tests.trained_checks import TrainedCheck, assert_checks, loss_falls
from tests.trainer.pretrain.pretrain_helpers import states_close, tiny_config, write_tiny_semantic


def read_metrics(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


# A trained figure, so its bound must hold on any CPU (issue 16): whole first and last epochs are
# compared (`tests.trained_checks.loss_falls`). Measured, last/first epoch: with every objective on,
# spatial <= 0.45, itl <= 0.70, ctl <= 0.39, total <= 0.47 over seeds 0-5 and both loss.normalize modes,
# while the kernel x thread matrix moves seed 0's ratios by < 0.04 (benchmarks/trained_tests_matrix.py).
# d2s starts near 0 (the dense cloud holds the keyframe, so both poolings agree at init) and, beside the
# other terms, may rise as they reshape the features; alone it falls to <= 0.2 of its start.
LOSS_FALL = 0.8
EVERY_OBJECTIVE = ("optim.epochs=4", "run.checkpoint_every=8", "run.keep_last=2")
EVERY_OBJECTIVE_TERMS = ("spatial", "itl", "ctl", "total")
D2S_ALONE = ("optim.epochs=3", "loss.spatial=false", "loss.itl=false", "loss.ctl=false", "data.temporal=false")


def falling_losses(data: Path, run: Path, overrides: tuple[str, ...], terms: tuple[str, ...],
                   seed: int = 0) -> list[TrainedCheck]:
    """Pretrain with ``overrides`` into ``run``; `loss_falls` of ``terms`` against `LOSS_FALL`."""
    pretrain(tiny_config(*overrides, f"run.seed={seed}"), data, run)
    return loss_falls(read_metrics(run), terms, LOSS_FALL)


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """The figures this module's tests assert, for `benchmarks/trained_tests_matrix.py`."""
    data = write_tiny_semantic(workdir / "data")
    return [*falling_losses(data, workdir / "every", EVERY_OBJECTIVE, EVERY_OBJECTIVE_TERMS, seed),
            *falling_losses(data, workdir / "d2s", D2S_ALONE, ("d2s",), seed)]


def test_losses_fall_with_every_objective_on(semantic_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    checks = falling_losses(semantic_data, run, EVERY_OBJECTIVE, EVERY_OBJECTIVE_TERMS)
    rows = read_metrics(run)
    assert len(rows) == 24 and list(rows[0]) == list(COLUMNS)
    assert all(r["loss_d2s"] not in ("", "nan") for r in rows)  # on, though its ratio is checked alone
    assert_checks(checks)
    assert [p.name for p in list_checkpoints(run)] == ["step-000000016.pt", "step-000000024.pt"]
    assert (run / "config.yaml").is_file() and (run / "backbone.pt").is_file()
    assert 0.0 <= float(rows[-1]["data_wait_share"]) <= 1.0 and float(rows[-1]["samples_per_s"]) > 0


def test_dense_to_sparse_loss_alone_falls(semantic_data: Path, tmp_path: Path) -> None:
    checks = falling_losses(semantic_data, tmp_path / "run", D2S_ALONE, ("d2s",))
    rows = read_metrics(tmp_path / "run")
    assert len(rows) == 18 and all(r["loss_spatial"] == r["loss_itl"] == r["loss_ctl"] == "" for r in rows)
    assert_checks(checks)


@pytest.mark.parametrize(
    "overrides",
    [
        ("loss.spatial=false",),
        ("loss.d2s=false", "data.dense=false"),
        ("loss.itl=false",),
        ("loss.ctl=false",),
        ("loss.spatial=false", "loss.ctl=false", "loss.d2s=false"),  # no 2D head in use at all
        ("loss.d2s=false", "loss.itl=false", "loss.ctl=false", "data.temporal=false", "data.dense=false"),  # SLidR-like
        ("loss.negatives=sample", "model.voxel=cylindrical"),
        ("loss.normalize=point_mean_renorm",),
        ("loss.normalize=mean_renorm",),
    ],
)
def test_each_switch_combination_runs(semantic_data: Path, tmp_path: Path, overrides: tuple[str, ...]) -> None:
    cfg = tiny_config("run.max_steps=2", *overrides)
    result = pretrain(cfg, semantic_data, tmp_path / "run")
    off = {o.split("=")[0].split(".")[1] for o in overrides if o.endswith("=false") and o.startswith("loss.")}
    assert result.steps == 2 and set(result.losses) == {"spatial", "d2s", "itl", "ctl", "total"} - off
    row = read_metrics(tmp_path / "run")[-1]
    assert all(row[f"loss_{t}"] == "" for t in off)


def test_explicit_temporal_objectives_are_refused_on_class_agnostic_superpixels(slic_data: Path, tmp_path: Path) -> None:
    for switch in ("loss.itl=true", "loss.ctl=true"):
        with pytest.raises(ConfigError, match=f"{switch}.*class-agnostic.*export-vfm"):
            pretrain(tiny_config(switch, "run.max_steps=2"), slic_data, tmp_path / "run")
    assert not (tmp_path / "run" / "backbone.pt").exists()
    baseline = tiny_config("loss.itl=false", "loss.ctl=false", "run.max_steps=2")
    assert pretrain(baseline, slic_data, tmp_path / "run").steps == 2  # SLIC ids are fine for Eq. 5 and 4


def test_auto_temporal_objectives_go_off_on_class_agnostic_superpixels(
    slic_data: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    run = tmp_path / "run"
    with caplog.at_level("WARNING", logger="superflow.trainer.pretrain.build"):
        result = pretrain(tiny_config("run.max_steps=2"), slic_data, run)
    assert result.steps == 2 and set(result.losses) == {"spatial", "d2s", "total"}
    assert result.backbone == run / "backbone.pt" and result.backbone.is_file()
    lines = [r.getMessage() for r in caplog.records if "(auto) off" in r.getMessage()]
    assert len(lines) == 1 and "class-agnostic" in lines[0] and "export-vfm" in lines[0]
    # The run folder records what ran, so a resume or a re-run with its config.yaml does the same.
    assert "itl: false" in (run / "config.yaml").read_text()


def test_auto_temporal_objectives_stay_on_for_semantic_superpixels(semantic_data: Path, tmp_path: Path) -> None:
    result = pretrain(tiny_config("run.max_steps=2"), semantic_data, tmp_path / "run")
    assert set(result.losses) == {"spatial", "d2s", "itl", "ctl", "total"}
    assert "itl: true" in (tmp_path / "run" / "config.yaml").read_text()
    # Without the neighbouring frames auto turns them off too, while an explicit true is refused.
    off = pretrain(tiny_config("run.max_steps=2", "data.temporal=false"), semantic_data, tmp_path / "off")
    assert set(off.losses) == {"spatial", "d2s", "total"}
    with pytest.raises(ConfigError, match="data.temporal=true"):
        tiny_config("loss.itl=true", "data.temporal=false")


@pytest.mark.parametrize("stop", [3, 6])  # mid-epoch (3 of 6 batches consumed) and at an epoch end
def test_resume_continues_exactly(semantic_data: Path, tmp_path: Path, stop: int) -> None:
    base = ("optim.epochs=2", "run.checkpoint_every=3")  # augmentation stays on (the default)
    straight = pretrain(tiny_config(*base, "run.max_steps=8"), semantic_data, tmp_path / "a")
    pretrain(tiny_config(*base, f"run.max_steps={stop}"), semantic_data, tmp_path / "b")
    resumed = pretrain(tiny_config(*base, "run.max_steps=8"), semantic_data, tmp_path / "b", resume=True)
    assert resumed.steps == 8
    assert states_close(straight.model.state_dict(), resumed.model.state_dict()) == []
    assert [int(r["step"]) for r in read_metrics(tmp_path / "b")] == list(range(1, 9))
    a, b = load_checkpoint(list_checkpoints(tmp_path / "a")[-1]), load_checkpoint(list_checkpoints(tmp_path / "b")[-1])
    assert (a["epoch"], a["step_in_epoch"]) == (b["epoch"], b["step_in_epoch"]) == (1, 2)
    exp_avg = [s["optimizer"]["state"][0]["exp_avg"] for s in (a, b)]
    torch.testing.assert_close(exp_avg[0], exp_avg[1], atol=1e-6, rtol=0)


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(
    semantic_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = step_module.pretrain_objectives
    calls = {"n": 0}

    def poisoned(*args, **kwargs):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        terms = real(*args, **kwargs)
        if calls["n"] == 5:
            terms.total = terms.total * float("nan")
        return terms

    monkeypatch.setattr(step_module, "pretrain_objectives", poisoned)
    run = tmp_path / "run"
    with pytest.raises(NonFiniteLossError, match="not finite at step 5"):
        pretrain(tiny_config("run.checkpoint_every=2", "optim.epochs=2"), semantic_data, run)
    names = [p.name for p in list_checkpoints(run)]
    assert names[-1] == "step-000000004.pt" and not (run / "backbone.pt").exists()
    state = load_checkpoint(list_checkpoints(run)[-1])
    assert all(bool(torch.isfinite(v).all()) for v in state["model"].values() if v.is_floating_point())


def test_run_folder_rules(semantic_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    with pytest.raises(CheckpointError, match="holds no checkpoint"):
        pretrain(tiny_config("run.max_steps=1"), semantic_data, run, resume=True)
    pretrain(tiny_config("run.max_steps=1", "optim.epochs=2"), semantic_data, run)
    again = pretrain(tiny_config("run.max_steps=1", "optim.epochs=2"), semantic_data, run, resume=True)
    assert again.steps == 1 and again.checkpoint == run / "checkpoints" / "step-000000001.pt"  # nothing left to do
    with pytest.raises(CheckpointError, match="pass --resume"):
        pretrain(tiny_config("run.max_steps=1"), semantic_data, run)
    with pytest.raises(CheckpointError, match="optim.lr"):
        pretrain(tiny_config("run.max_steps=2", "optim.epochs=2", "optim.lr=0.5"), semantic_data, run, resume=True)
