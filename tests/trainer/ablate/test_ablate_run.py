"""`run_ablation` end to end on tiny shards: the table equals the cells' own evaluations, finished
cells are not rerun, an interrupted unit resumes to the same result, and --jobs 2 equals --jobs 1."""

from __future__ import annotations

import json
import math
import shutil
import statistics
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from superflow.trainer.ablate.ablation import AblationReport, run_ablation
from superflow.trainer.ablate.grid import load_grid
from superflow.trainer.ablate.plan import AblationSettings
from superflow.trainer.ablate.cell import REQUEST_FILE
from superflow.trainer.cli import main
from superflow.trainer.errors import AblationError
from superflow.trainer.pretrain.checkpoint import list_checkpoints
from tests.trainer.ablate.conftest import write_grid

pytestmark = pytest.mark.slow
PROBES = ("linear_probe", "finetune")


def settings(data: Path, out: Path, grid: Path) -> AblationSettings:
    return AblationSettings(grid=load_grid(grid), data=data, out=out, seeds=2, probes=PROBES, fraction=0.5,
                            device="cpu")


@pytest.fixture(scope="module")
def finished(ablate_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[AblationSettings, AblationReport]:
    root = tmp_path_factory.mktemp("ablation")
    config = settings(ablate_data, root / "out", write_grid(root / "grid.yaml"))
    return config, run_ablation(config, jobs=2)


def cell_scores(out: Path, row: str, seed: int, folder: str, voting: bool) -> float:
    document = json.loads((out / row / f"seed-{seed}" / folder / "eval.json").read_text())
    return 100.0 * document["with_voting" if voting else "without_voting"]["miou"]


def test_table_equals_the_cells_own_evaluations(finished: tuple[AblationSettings, AblationReport]) -> None:
    config, report = finished
    assert not report.summary.failures and len(report.summary.outcomes) == 4  # 2 rows x 2 seeds; every-tv shares
    table = json.loads(report.document.read_text())
    assert [r["name"] for r in table["rows"]] == ["spatial", "every", "every-tv"]
    means = {}
    for row, owner, voting in (("spatial", "spatial", False), ("every", "every", False), ("every-tv", "every", True)):
        entry = next(r for r in table["rows"] if r["name"] == row)
        for mode, folder in (("linear_probe", "lp"), ("finetune", "finetune-0.5")):
            values = [cell_scores(config.out, owner, seed, folder, voting) for seed in (0, 1)]
            probe = entry["probes"][mode]
            assert probe["miou_by_seed"] == {"0": values[0], "1": values[1]}
            assert probe["n"] == 2 and math.isclose(probe["mean"], statistics.fmean(values))
            assert math.isclose(probe["std"], statistics.stdev(values))
            means[row, mode] = probe["mean"]
        assert entry["peak_memory_bytes_by_seed"]["0"] > 100 * 2**20 and entry["memory_kind"] == "process_max_rss"
    for mode in PROBES:
        every = next(r for r in table["rows"] if r["name"] == "every")["probes"][mode]
        assert math.isclose(every["delta_first"]["delta"], means["every", mode] - means["spatial", mode])
        tv = next(r for r in table["rows"] if r["name"] == "every-tv")["probes"][mode]
        assert math.isclose(tv["delta_prev"]["delta"], means["every-tv", mode] - means["every", mode])
    lines = report.text.splitlines()
    rows = [line for line in lines if line.startswith("| ") and line[2].isdigit()]
    assert len(rows) == 3 and all(line.count("|") == 11 for line in rows)  # #, row, n, 2 x 3 probe columns, memory
    lp = next(r for r in table["rows"] if r["name"] == "every")["probes"]["linear_probe"]
    assert f"{lp['mean']:.2f} ± {lp['std']:.2f}" in rows[1] and "every term" in rows[1]
    assert "trains what row every trains" in report.text and "demo-random-init" in report.text
    assert report.plot is not None and report.plot.read_bytes()[:4] == b"\x89PNG"


def _stamps(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


def test_finished_cells_are_not_rerun(finished: tuple[AblationSettings, AblationReport]) -> None:
    config, report = finished
    before = {row: _stamps(config.out / row) for row in ("spatial", "every")}
    again = run_ablation(config, jobs=2)
    assert again.summary.outcomes == () and not again.summary.failures
    assert {row: _stamps(config.out / row) for row in ("spatial", "every")} == before
    assert json.loads(again.document.read_text())["rows"] == json.loads(report.document.read_text())["rows"]


def test_interrupted_units_resume_or_restart_to_the_same_result(finished: tuple[AblationSettings, AblationReport],
                                                                tmp_path: Path) -> None:
    config, report = finished
    out = Path(shutil.copytree(config.out, tmp_path / "out"))
    resumable, restart = out / "every" / "seed-0", out / "every" / "seed-1"
    # seed 0 as if killed after the step-2 checkpoint: later checkpoints, the export and the probes' outputs
    # are gone, and the fine-tune was half-way (its config and metrics written, no model).
    for checkpoint in list_checkpoints(resumable / "pretrain")[1:]:
        checkpoint.unlink()
    for name in ("pretrain/backbone.pt", "pretrain.json", "lp/result.json", "lp/model.pt", "lp/eval.json",
                 "finetune-0.5/result.json", "finetune-0.5/model.pt", "finetune-0.5/eval.json"):
        (resumable / name).unlink()
    # seed 1 as if killed before its first checkpoint: a pretraining folder with a config and metrics only.
    shutil.rmtree(restart / "pretrain" / "checkpoints")
    for name in ("pretrain/backbone.pt", "pretrain.json", "lp/result.json", "finetune-0.5/result.json"):
        (restart / name).unlink()
    untouched = _stamps(out / "spatial")
    resumed = run_ablation(AblationSettings(**{**config.__dict__, "out": out}), only=("every-tv",), jobs=2)
    assert sorted(o.key for o in resumed.summary.outcomes) == ["every/seed-0", "every/seed-1"]
    first, second = (json.loads((unit / "pretrain.json").read_text()) for unit in (resumable, restart))
    assert (first["resumed"], first["steps"], second["resumed"], second["steps"]) == (True, 6, False, 6)
    assert _stamps(out / "spatial") == untouched
    assert scores(resumed) == scores(report)


def scores(report: AblationReport) -> list[tuple[str, dict]]:
    """Every row's per-probe values, means, spreads and comparisons (not the peak memory, which each
    fresh process measures anew)."""
    return [(r["name"], r["probes"]) for r in json.loads(report.document.read_text())["rows"]]


def test_two_jobs_give_what_one_job_gives(finished: tuple[AblationSettings, AblationReport], tmp_path: Path) -> None:
    config, report = finished
    single = run_ablation(AblationSettings(**{**config.__dict__, "out": tmp_path / "out"}), only=("spatial",), jobs=1)
    assert [o.key for o in single.summary.outcomes] == ["spatial/seed-0", "spatial/seed-1"]  # one after the other
    assert scores(single)[0] == scores(report)[0]


def test_a_unit_another_command_is_running_is_left_to_it(finished: tuple[AblationSettings, AblationReport],
                                                          tmp_path: Path) -> None:
    """Two ablate commands handed one unit (overlapping --only or --cell on one --out): the second
    fails that unit, naming the lock's owner, and writes nothing in it."""
    from superflow.schemas.lock import output_lock

    config, _ = finished
    out = Path(shutil.copytree(config.out, tmp_path / "out"))
    unit = out / "spatial" / "seed-1"
    (unit / "lp" / "result.json").unlink()  # unfinished: this command would run it
    with output_lock(unit):  # held by this live process, as by the other command
        before = _stamps(unit)
        report = run_ablation(AblationSettings(**{**config.__dict__, "out": out}), only=("spatial",), jobs=1)
        assert _stamps(unit) == before
    assert list(report.summary.failures) == ["spatial/seed-1"]
    assert "OutputLockedError: another run is writing to" in report.summary.failures["spatial/seed-1"]
    assert str(unit) in report.summary.failures["spatial/seed-1"]


def test_a_folder_of_another_config_is_refused_and_noted(finished: tuple[AblationSettings, AblationReport],
                                                          tmp_path: Path) -> None:
    config, _ = finished
    out = Path(shutil.copytree(config.out, tmp_path / "out"))
    request = out / "spatial" / "seed-1" / "lp" / REQUEST_FILE
    stored = json.loads(request.read_text())
    stored["probe"]["optim.epochs"] = 99
    request.write_text(json.dumps(stored))
    changed = AblationSettings(**{**config.__dict__, "out": out})
    with pytest.raises(AblationError, match=r"spatial/seed-1/lp was run with another config \(probe.optim.epochs"):
        run_ablation(changed)
    table = run_ablation(changed, report_only=True)
    spatial = json.loads(table.document.read_text())["rows"][0]
    assert spatial["probes"]["linear_probe"]["n"] == 1 and "another config" in spatial["notes"][0]


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks a failing unit by asking for CUDA where there is none")
def test_a_failed_unit_is_reported_and_the_table_still_printed(ablate_data: Path, tmp_path: Path) -> None:
    args = ["ablate", "--grid", str(write_grid(tmp_path / "grid.yaml")), "--data", str(ablate_data), "--out",
            str(tmp_path / "out"), "--seeds", "1", "--only", "spatial", "--device", "cuda"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1 and "cells failed: spatial/seed-0: ConfigError" in result.output
    assert "| 1 | spatial only | 0/1 |" in result.output


def test_the_command_collects_what_exists(finished: tuple[AblationSettings, AblationReport], tmp_path: Path) -> None:
    config, report = finished
    out = Path(shutil.copytree(config.out, tmp_path / "out"))
    shutil.rmtree(out / "every" / "seed-1")
    args = ["ablate", "--grid", str(tmp_path / "grid.yaml"), "--data", str(config.data), "--out", str(out),
            "--seeds", "2", "--probe", "both", "--fraction", "0.5", "--device", "cpu", "--report-only"]
    write_grid(tmp_path / "grid.yaml")
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert "| 2 | every term | 1/2 |" in result.output and "| 1 | spatial only | 2/2 |" in result.output
    assert not (out / "every" / "seed-1").exists()  # report-only runs nothing
