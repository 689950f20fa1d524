"""One pretraining step of each objective on CUDA: fp32, then bf16 and fp16 AMP finite and close to it."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import pytest
import torch

from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import describe_data
from superflow.trainer.pretrain.build import build_model, build_optimizer, build_scheduler
from superflow.trainer.pretrain.checkpoint import seed_everything
from superflow.trainer.pretrain.distributed import DistContext
from superflow.trainer.pretrain.step import train_step
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA, stand_in_amp, tensors_of
from tests.trainer.pretrain.pretrain_helpers import tiny_config

pytestmark = NEEDS_CUDA

ALL_OFF = ("loss.spatial=false", "loss.d2s=false", "loss.itl=false", "loss.ctl=false")
OBJECTIVES = {
    "spatial": ("loss.spatial=true",),
    "d2s": ("loss.d2s=true",),
    "itl": ("loss.itl=true",),
    "ctl": ("loss.ctl=true",),
    "all": ("loss.spatial=true", "loss.d2s=true", "loss.itl=true", "loss.ctl=true"),
}
# Relative tolerance of each AMP loss against fp32 on the same weights and batch.
TOLERANCE = {"bf16": 5e-2, "fp16": 1e-2}


def one_step(data: Path, overrides: tuple[str, ...], amp_mode: str, init: dict[str, torch.Tensor]) -> dict[str, Any]:
    """Loss values, parameters and scaler scale after one `train_step` from the weights ``init``."""
    config = tiny_config(*ALL_OFF, *overrides, f"optim.amp={amp_mode if DEVICE.type == 'cuda' else 'off'}")
    seed_everything(0)
    model = build_model(config, describe_data(data))
    model.load_state_dict(init)
    model.to(DEVICE)
    optimizer = build_optimizer(model, config.optim)
    scheduler = build_scheduler(optimizer, config.optim, total_steps=10)
    amp = stand_in_amp(amp_mode, DEVICE)
    batch = next(iter(build_loader(data, config.data, seed=0))).to(DEVICE)
    assert all(t.device.type == DEVICE.type for t in tensors_of(batch))
    ctx = DistContext(0, 1, 0, DEVICE, False)
    terms = train_step(model, batch, config=config, optimizer=optimizer, scheduler=scheduler, amp=amp, ctx=ctx, step=1)
    return {
        "losses": terms.values(),
        "params": {k: v.detach().float().cpu() for k, v in model.state_dict().items() if v.is_floating_point()},
        "scale": amp.scaler.get_scale() if amp.scaler is not None else None,
    }


@pytest.mark.parametrize("objective", list(OBJECTIVES))
def test_one_step_of_each_objective_under_amp_is_finite_and_close_to_fp32(cuda_semantic_data: Path,
                                                                         objective: str) -> None:
    overrides = OBJECTIVES[objective]
    seed_everything(0)
    init = copy.deepcopy(build_model(tiny_config(*ALL_OFF, *overrides), describe_data(cuda_semantic_data)).state_dict())
    fp32 = one_step(cuda_semantic_data, overrides, "off", init)
    assert all(math.isfinite(v) for v in fp32["losses"].values())
    expected_terms = {"total", *(o.split("=")[0].split(".")[1] for o in overrides)}
    assert set(fp32["losses"]) == expected_terms
    for mode, tol in TOLERANCE.items():
        low = one_step(cuda_semantic_data, overrides, mode, init)
        for name, value in low["losses"].items():
            assert math.isfinite(value), f"{mode} {name} = {value}"
            want = fp32["losses"][name]
            assert abs(value - want) <= tol * max(1.0, abs(want)), f"{mode} {name}: {value} vs fp32 {want}"
        assert all(bool(torch.isfinite(p).all()) for p in low["params"].values()), f"{mode}: non-finite weights"
        moved = any(not torch.equal(low["params"][k], init[k].float()) for k in low["params"])
        if low["scale"] is None:
            assert moved, f"{mode}: the step did not change the weights"
        else:  # fp16: the first step may overflow, in which case the scaler skips it and halves its scale
            assert moved or low["scale"] < 65536.0
