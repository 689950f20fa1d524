"""The downstream commands end to end on tiny data: linear-probe, finetune, evaluate, report."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from superflow.trainer.cli import main
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY
from tests.trainer.downstream.test_downstream_train import export_backbone_file


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_commands_end_to_end(scans_dir: Path, tmp_path: Path) -> None:
    export_backbone_file(tmp_path / "pretrain" / "backbone.pt")
    lp_random = tmp_path / "lp-random"
    lp_pretrained = tmp_path / "lp-pretrained"
    ft = tmp_path / "ft-25"
    out = _invoke("linear-probe", "--data", str(scans_dir), "--out", str(lp_random), "--init", "random",
                  *TINY, "model.width_scale=0.125", "optim.epochs=2", "run.cache_features=true", *NO_AUGMENT)
    assert "linear_probe: 4 steps on 3 scans" in out
    # A pretraining run folder works as --init too (its backbone.pt is used).
    _invoke("linear-probe", "--data", str(scans_dir), "--out", str(lp_pretrained), "--init", str(tmp_path / "pretrain"),
            *TINY, "optim.epochs=2")
    out = _invoke("finetune", "--data", str(scans_dir), "--out", str(ft), "--init", "random", "--fraction", "0.25",
                  *TINY, "optim.epochs=2")
    assert "finetune: 2 steps on 1 scans" in out
    for run in (lp_random, lp_pretrained, ft):
        assert {"config.yaml", "metrics.csv", "model.pt"} <= {p.name for p in run.iterdir()}
        out = _invoke("evaluate", "--data", str(scans_dir), "--model", str(run / "model.pt"), "--device", "cpu")
        assert "mIoU without voting" in out and "with temporal voting (sigma 0.3 m)" in out
    # One list per portion for every run on this data (the stride rule: this folder is not nuScenes).
    assert sorted(p.name for p in (scans_dir / "portions").iterdir()) == ["10pct.txt", "1pct.txt", "25pct.txt",
                                                                         "full.txt", "half.txt"]
    assert (ft / "portion.txt").read_text().splitlines()[-1] == "scan-00-00"  # 25%: every 4th of 3 scans
    report_dir = tmp_path / "report"
    out = _invoke("report", "--runs", str(lp_random), str(lp_pretrained), str(ft), "--out", str(report_dir))
    lines = out.splitlines()
    header = next(line for line in lines if line.startswith("| Method"))
    assert [c.strip() for c in header.strip("|").split("|")] == ["Method", "LP", "1%", "5%", "10%", "25%", "Full"]
    random_row = next(line for line in lines if line.startswith("| Random init"))
    cells = [c.strip() for c in random_row.strip("|").split("|")]
    lp = json.loads((lp_random / "eval.json").read_text())
    assert cells[1] == f"{100 * lp['without_voting']['miou']:.2f} / {100 * lp['with_voting']['miou']:.2f}"
    assert cells[5] != "—" and cells[2] == cells[6] == "—"
    assert any(line.startswith("| Pretrained: pretrain ") for line in lines)
    assert "demo-random-init" in out and "not a paper result" in out
    names = {p.name for p in report_dir.iterdir()}
    assert {"results.md", "per_class_iou.png", "bev_0_lp-random.png", "bev_2_ft-25.png"} <= names


def test_commands_report_errors_without_a_traceback(scans_dir: Path, tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["linear-probe", "--data", str(scans_dir), "--out", str(tmp_path / "x"),
                                       "--init", "random", "data.fraction=2"])
    assert result.exit_code != 0 and "data.fraction must lie in (0, 1]" in result.output
    result = CliRunner().invoke(main, ["report", "--runs", str(scans_dir), "--out", str(tmp_path / "r")])
    assert result.exit_code != 0 and "no evaluation" in result.output


def test_report_on_an_unevaluated_run_gives_an_evaluate_command_that_works(scans_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "lp"
    _invoke("linear-probe", "--data", str(scans_dir), "--out", str(run), "--init", "random", *TINY, "optim.epochs=1")
    result = CliRunner().invoke(main, ["report", "--runs", str(run), "--out", str(tmp_path / "r")])
    assert result.exit_code != 0
    command = " ".join(result.output.split()).split("`")[1]
    assert command == f"superflow-train evaluate --data {scans_dir} --model {run}"
    _invoke(*command.split()[1:], "--device", "cpu")  # the advice, as given, is a complete command
    _invoke("report", "--runs", str(run), "--out", str(tmp_path / "r"))
