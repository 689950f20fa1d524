"""A resumed pretraining run logs the same metrics.csv as an uninterrupted one, loss for loss (issue 21.9).

Windows of ``run.log_every`` = 4 steps over 8 steps; the run is stopped mid-window (``run.max_steps``) or
killed after a checkpoint taken mid-window (rows written past the checkpoint, then the run resumed from
it), and resumed. The loss columns must equal the uninterrupted run's as written (bitwise: the same sums
in the same order), the steps too; only the wall-time columns may differ.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from superflow.trainer.pretrain.checkpoint import list_checkpoints, load_checkpoint
from superflow.trainer.pretrain.loop import pretrain
from tests.trainer.pretrain.pretrain_helpers import states_close, tiny_config

BASE = ("optim.epochs=2", "run.log_every=4", "run.checkpoint_every=3")
WALL_TIME = ("samples_per_s", "data_wait_share")


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as handle:
        return [{k: v for k, v in row.items() if k not in WALL_TIME} for row in csv.DictReader(handle)]


@pytest.fixture(scope="module")
def straight(semantic_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("straight") / "run"
    pretrain(tiny_config(*BASE, "run.max_steps=8"), semantic_data, run)
    return run


@pytest.mark.parametrize("stop", [3, 5, 4])  # open window at the stop (3, 5), and a stop on a window end (4)
def test_a_run_stopped_and_resumed_logs_what_an_uninterrupted_one_does(
    semantic_data: Path, straight: Path, tmp_path: Path, stop: int
) -> None:
    run = tmp_path / "run"
    stopped = pretrain(tiny_config(*BASE, f"run.max_steps={stop}"), semantic_data, run)
    assert [int(r["step"]) for r in _rows(run)] == sorted({*range(4, stop + 1, 4), stop})  # the stop logs
    resumed = pretrain(tiny_config(*BASE, "run.max_steps=8"), semantic_data, run, resume=True)
    final = load_checkpoint(list_checkpoints(straight)[-1])["model"]
    assert states_close(resumed.model.backbone.state_dict(), final, atol=0) == []  # bitwise-equal weights
    assert _rows(run) == _rows(straight)
    assert [int(r["step"]) for r in _rows(run)] == [4, 8]
    assert stopped.losses and f"{resumed.losses['total']:.6g}" == _rows(straight)[-1]["loss_total"]


def test_a_run_killed_after_a_mid_window_checkpoint_resumes_its_window(
    semantic_data: Path, straight: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    pretrain(tiny_config(*BASE, "run.max_steps=7"), semantic_data, run)  # checkpoints at 3, 6, 7; rows 4, 7
    for path in list_checkpoints(run)[-1:]:
        path.unlink()  # as if killed after step 7's row but before its checkpoint: resume from step 6
    assert load_checkpoint(list_checkpoints(run)[-1])["window"][0]["steps"] == 2  # steps 5 and 6
    pretrain(tiny_config(*BASE, "run.max_steps=8"), semantic_data, run, resume=True)
    assert _rows(run) == _rows(straight)


def test_resuming_with_nothing_left_keeps_the_last_row(semantic_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    pretrain(tiny_config(*BASE, "run.max_steps=3"), semantic_data, run)
    before = _rows(run)
    pretrain(tiny_config(*BASE, "run.max_steps=3"), semantic_data, run, resume=True)
    assert _rows(run) == before and [int(r["step"]) for r in before] == [3]
