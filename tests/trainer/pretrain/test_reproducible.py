"""Reproducibility: two identical pretraining runs on one machine with one thread give identical
metrics.csv (every loss, every learning rate) and identical backbone weights, however loaded the
machine is. Only the timing columns differ. See README "Reproducibility" for what is not promised."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from superflow.trainer.pretrain.loop import pretrain
from tests.trainer.pretrain.pretrain_helpers import tiny_config

TIMING = ("samples_per_s", "data_wait_share")  # wall-clock measurements, not results


def _metrics(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as handle:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(handle)]


@pytest.mark.slow
def test_two_identical_runs_give_identical_metrics_and_weights(semantic_data: Path, tmp_path: Path) -> None:
    assert torch.get_num_threads() == 1  # the conftest pins one thread, as the README asks for
    cfg = tiny_config("optim.epochs=1", "data.num_workers=1", "run.checkpoint_every=100")
    pretrain(cfg, semantic_data, tmp_path / "a")
    # The second run competes with a busy process: load changes timings, never results.
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        pretrain(cfg, semantic_data, tmp_path / "b")
    finally:
        burner.kill()
        burner.wait()
    first, second = _metrics(tmp_path / "a"), _metrics(tmp_path / "b")
    assert len(first) == 6 and first == second
    a = torch.load(tmp_path / "a" / "backbone.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "b" / "backbone.pt", weights_only=True)["state_dict"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
