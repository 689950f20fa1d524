"""Checkpoint files, RNG capture, metrics truncation and AMP set-up, without a training run."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import CheckpointError, NonFiniteLossError
from superflow.trainer.pretrain.build import amp_setup
from superflow.trainer.pretrain.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    capture_rng,
    list_checkpoints,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
)
from superflow.trainer.pretrain.metrics_log import MetricsLog


def state(step: int) -> dict[str, object]:
    return {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "step": step, "rng": [capture_rng()]}


def test_atomic_checkpoints_keep_the_last_k(tmp_path: Path) -> None:
    module = torch.nn.Linear(2, 2)
    for step in (1, 2, 3, 4):
        save_checkpoint(state(step), tmp_path, keep_last=2, modules=[module])
    assert [p.name for p in list_checkpoints(tmp_path)] == ["step-000000003.pt", "step-000000004.pt"]
    assert not [p for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith(".")]  # no temporaries left
    assert load_checkpoint(list_checkpoints(tmp_path)[-1])["step"] == 4


def test_nan_weights_never_reach_disk(tmp_path: Path) -> None:
    module = torch.nn.Linear(2, 2)
    with torch.no_grad():
        module.weight[0, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match="weight is not finite at step 7"):
        save_checkpoint(state(7), tmp_path, keep_last=2, modules=[module])
    assert list_checkpoints(tmp_path) == []


def test_foreign_files_are_refused(tmp_path: Path) -> None:
    torch.save({"format": "something.else"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a SuperFlow pretraining checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({**state(1), "format_version": 99}, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="format version 99"):
        load_checkpoint(tmp_path / "v99.pt")


def test_rng_states_round_trip_through_a_weights_only_file(tmp_path: Path) -> None:
    torch.save(capture_rng(), tmp_path / "rng.pt")
    expected = (torch.rand(3), np.random.rand(3), random.random())
    restore_rng(torch.load(tmp_path / "rng.pt", weights_only=True))
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(expected[0], again[0]) and np.array_equal(expected[1], again[1]) and expected[2] == again[2]


def test_metrics_rows_after_the_checkpoint_are_dropped_on_resume(tmp_path: Path) -> None:
    log = MetricsLog(tmp_path / "metrics.csv")
    for step in range(1, 6):
        log.append({"step": step, "epoch": 0, "loss_total": 1.0 / step})
    MetricsLog(tmp_path / "metrics.csv", resume_step=3).append({"step": 4, "epoch": 0, "loss_total": 0.5})
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["1", "2", "3", "4"]
    with pytest.raises(KeyError, match="unknown columns"):
        log.append({"step": 9, "los_total": 1.0})


def test_amp_is_cuda_only() -> None:
    cpu = torch.device("cpu")
    assert amp_setup("auto", cpu).dtype is None and amp_setup("off", cpu).scaler is None
    with pytest.raises(ConfigError, match="needs a CUDA device"):
        amp_setup("bf16", cpu)
