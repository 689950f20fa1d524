"""One optimisation step: forward, objectives, finiteness check, backward, clipping, update.

`train_step` is the step the loop runs; its phases are functions of their own (`step_objectives`,
`backward`, `update`) so that `benchmarks/bench_train_step.py` times the very code that trains.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LRScheduler

from superflow.trainer.data.batch import TripletBatch
from superflow.trainer.errors import NonFiniteLossError
from superflow.trainer.pretrain.build import Amp
from superflow.trainer.pretrain.distributed import DistContext, any_rank
from superflow.trainer.pretrain.model import StepEmbeddings
from superflow.trainer.pretrain.objectives import LossTerms, pretrain_objectives
from superflow.trainer.settings import LossConfig, PretrainConfig


def train_step(
    model: nn.Module,
    batch: TripletBatch,
    *,
    config: PretrainConfig,
    optimizer: Optimizer,
    scheduler: LRScheduler,
    amp: Amp,
    ctx: DistContext,
    step: int,
) -> LossTerms:
    """Run step number ``step`` (1-based) on ``batch`` (already on the device); returns its loss terms.

    Raises NonFiniteLossError, on every rank at once, before the weights change when the loss or the
    gradient is not finite.
    """
    with amp.autocast():
        embeddings = model(batch)
    terms = step_objectives(embeddings, batch, config.loss)
    if any_rank(not bool(torch.isfinite(terms.total.detach())), ctx):
        raise NonFiniteLossError(
            f"the loss is not finite at step {step} (terms {terms.values()}, rank {ctx.rank} samples "
            f"{batch.current.sample_tokens}); the run stopped and kept its last good checkpoint. Check those "
            "samples' shards, then resume with --resume and a lower optim.lr or optim.grad_clip_norm"
        )
    backward(terms.total, optimizer, amp)
    update(model, optimizer, scheduler, amp, grad_clip_norm=config.optim.grad_clip_norm, step=step, terms=terms)
    return terms


def step_objectives(embeddings: StepEmbeddings, batch: TripletBatch, loss: LossConfig) -> LossTerms:
    """The switched-on objectives of one step. They run outside autocast: dot products at temperature
    0.07 need float32."""
    return pretrain_objectives(embeddings, (batch.prev_is_fallback, batch.next_is_fallback), loss)


def backward(total: Tensor, optimizer: Optimizer, amp: Amp) -> None:
    """Clear the gradients and backpropagate ``total``; under fp16 scaled, then unscaled for clipping."""
    optimizer.zero_grad(set_to_none=True)
    if amp.scaler is not None:
        amp.scaler.scale(total).backward()
        amp.scaler.unscale_(optimizer)
    else:
        total.backward()


def update(
    model: nn.Module,
    optimizer: Optimizer,
    scheduler: LRScheduler,
    amp: Amp,
    *,
    grad_clip_norm: float | None,
    step: int,
    terms: LossTerms,
) -> None:
    """Clip the gradient norm, step the optimizer (refusing a non-finite gradient) and the schedule.

    Raises:
        NonFiniteLossError: the gradient norm is not finite without a gradient scaler (with one, the
            scaler skips the update itself).
    """
    clip = grad_clip_norm if grad_clip_norm is not None else math.inf
    norm = torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
    if amp.scaler is not None:
        amp.scaler.step(optimizer)  # skips the update itself when fp16 gradients overflowed
        amp.scaler.update()
    else:
        if not bool(torch.isfinite(norm)):
            # Gradients are all-reduced, so every rank sees the same norm and stops here together.
            raise NonFiniteLossError(
                f"the gradient norm is not finite at step {step} although the loss is {terms.values()}; the run "
                "stopped before updating the weights. Resume with --resume and a lower optim.lr"
            )
        optimizer.step()
    scheduler.step()
