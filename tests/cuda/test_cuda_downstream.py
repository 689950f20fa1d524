"""Fine-tuning and evaluation (temporal voting included) on the GPU score as on the CPU (within 5 points)."""

from __future__ import annotations

from pathlib import Path

import pytest

from superflow.trainer.downstream.evaluate import evaluate_model
from superflow.trainer.downstream.train import train_downstream
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA
from tests.trainer.downstream.helpers import NO_AUGMENT, tiny_config, write_scans_folder

pytestmark = NEEDS_CUDA


def test_finetune_and_evaluate_on_the_device_match_the_cpu(tmp_path: Path) -> None:
    scans = write_scans_folder(tmp_path / "scans")
    results = {}
    for device in dict.fromkeys(("cpu", DEVICE.type)):
        config = tiny_config("optim.epochs=2", f"run.device={device}", *NO_AUGMENT)
        run = tmp_path / f"ft-{device}"
        trained = train_downstream(config, scans, run, mode="finetune", init="random")
        results[device] = (trained.losses, evaluate_model(run, scans, device=device, write=False))
    cpu_losses, cpu_eval = results["cpu"]
    losses, scored = results[DEVICE.type]
    assert scored.miou == pytest.approx(cpu_eval.miou, abs=0.05)
    assert scored.voted_miou is not None and scored.voted_miou == pytest.approx(cpu_eval.voted_miou, abs=0.05)
    assert losses["loss_total"] == pytest.approx(cpu_losses["loss_total"], rel=0.05)
