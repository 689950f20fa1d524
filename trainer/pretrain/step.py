"""One optimisation step: forward, objectives, finiteness check, backward, clipping, update."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LRScheduler

from superflow.trainer.data.batch import TripletBatch
from superflow.trainer.errors import NonFiniteLossError
from superflow.trainer.pretrain.build import Amp
from superflow.trainer.pretrain.distributed import DistContext, any_rank
from superflow.trainer.pretrain.objectives import LossTerms, pretrain_objectives
from superflow.trainer.settings import PretrainConfig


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
    # The objectives run outside autocast: dot products at temperature 0.07 need float32.
    terms = pretrain_objectives(embeddings, (batch.prev_is_fallback, batch.next_is_fallback), config.loss)
    if any_rank(not bool(torch.isfinite(terms.total.detach())), ctx):
        raise NonFiniteLossError(
            f"the loss is not finite at step {step} (terms {terms.values()}, rank {ctx.rank} samples "
            f"{batch.current.sample_tokens}); the run stopped and kept its last good checkpoint. Check those "
            "samples' shards, then resume with --resume and a lower optim.lr or optim.grad_clip_norm"
        )
    optimizer.zero_grad(set_to_none=True)
    if amp.scaler is not None:
        amp.scaler.scale(terms.total).backward()
        amp.scaler.unscale_(optimizer)
    else:
        terms.total.backward()
    clip = config.optim.grad_clip_norm
    norm = torch.nn.utils.clip_grad_norm_(model.parameters(), clip if clip is not None else math.inf)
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
    return terms
