"""An interrupted CUDA run resumed from its checkpoint ends with the weights of an uninterrupted one."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
import torch

from superflow.trainer.pretrain.checkpoint import list_checkpoints, load_checkpoint
from superflow.trainer.pretrain.loop import pretrain
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA
from tests.trainer.pretrain.pretrain_helpers import states_close, tiny_config

pytestmark = NEEDS_CUDA


@pytest.mark.parametrize("amp", ["off", "fp16"])  # fp16: the GradScaler's state is restored too
def test_resume_on_cuda_continues_exactly(cuda_semantic_data: Path, tmp_path: Path, amp: str) -> None:
    if DEVICE.type != "cuda" and amp != "off":
        pytest.skip("AMP is CUDA-only in the trainer (optim.amp)")
    base = ("optim.epochs=2", "run.checkpoint_every=3", f"run.device={DEVICE.type}", f"optim.amp={amp}")
    # Atomics (index_add_ on CUDA) sum in a different order each run; the deterministic variants make
    # two runs comparable bit for bit. warn_only: an op without one warns, and the message below names it.
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            straight = pretrain(tiny_config(*base, "run.max_steps=8"), cuda_semantic_data, tmp_path / "a")
            pretrain(tiny_config(*base, "run.max_steps=4"), cuda_semantic_data, tmp_path / "b")
            resumed = pretrain(tiny_config(*base, "run.max_steps=8"), cuda_semantic_data, tmp_path / "b", resume=True)
    finally:
        torch.use_deterministic_algorithms(False)
    nondeterministic = sorted({str(w.message)[:160] for w in caught if "deterministic" in str(w.message)})
    assert resumed.steps == 8
    assert next(resumed.model.parameters()).device.type == DEVICE.type
    differ = states_close(straight.model.state_dict(), resumed.model.state_dict(), atol=0.0)
    assert differ == [], f"weights differ after resume: {differ[:5]}; ops without a deterministic variant: {nondeterministic}"
    a, b = (load_checkpoint(list_checkpoints(tmp_path / run)[-1]) for run in ("a", "b"))
    assert (a["epoch"], a["step_in_epoch"]) == (b["epoch"], b["step_in_epoch"]) == (1, 2)
    assert a["rng"][0]["cuda"] or DEVICE.type != "cuda"  # the CUDA RNG states are part of the checkpoint
    if amp == "fp16":
        assert a["scaler"] is not None and a["scaler"]["scale"] == b["scaler"]["scale"]
