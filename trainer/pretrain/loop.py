"""`pretrain`: the SuperFlow++ pretraining loop, one readable function (STYLE.md principle 12).

Per step (paper Sec. 4, 5.1): the batch's keyframe clouds at t, t - dt, t + dt and the dense cloud at t
go through the backbone (`model.PretrainModel`), the heads give superpoint embeddings Q and superpixel
embeddings K, and the switched-on objectives (`objectives.py`: spatial Eq. 5, D2S Eq. 4, ITL Eq. 6,
CTL Eq. 7) are summed with their weights. AdamW and a OneCycle schedule over
``optim.epochs * len(loader)`` steps update backbone and heads.

Run folder::

    <run>/config.yaml           the resolved config
    <run>/metrics.csv           see metrics_log.py
    <run>/checkpoints/          see checkpoint.py (every run.checkpoint_every steps and at the end)
    <run>/backbone.pt           see export.py (written at the end)
    <run>/samples/rank-R.txt    "epoch token" per trained sample, per rank (run.record_samples only)

Resume (``resume=True``) continues exactly from the newest checkpoint: weights, optimizer, scheduler,
RNG states; the loader is a pure function of (seed, epoch), so the batches of the interrupted epoch
already consumed are skipped. Under torchrun every rank runs this function; only rank 0 writes files.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch.utils.data import DataLoader

from superflow.schemas.config import save_resolved_config
from superflow.schemas.progress import progress_bar
from superflow.trainer.data.batch import TripletBatch
from superflow.trainer.data.index import load_index
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import describe_data
from superflow.trainer.errors import CheckpointError
from superflow.trainer.pretrain import distributed as ddp
from superflow.trainer.pretrain.build import (
    Position,
    amp_setup,
    build_model,
    build_optimizer,
    build_scheduler,
    check_resumable,
    preflight_shards,
    resolve_for_data,
    restore_training_state,
    training_state,
)
from superflow.trainer.pretrain.checkpoint import (
    capture_rng,
    check_finite_parameters,
    latest_checkpoint,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
    seed_everything,
)
from superflow.trainer.pretrain.export import backbone_record, save_backbone
from superflow.trainer.pretrain.metrics_log import MetricsLog, WindowMeter
from superflow.trainer.pretrain.model import PretrainModel
from superflow.trainer.pretrain.step import train_step
from superflow.trainer.settings import PretrainConfig

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PretrainResult:
    """What a finished run leaves.

    Attributes:
        run_dir: the run folder.
        steps: optimizer steps done in total.
        losses: the last logged window's mean loss terms (``total`` included).
        checkpoint: the final checkpoint (None on ranks other than 0).
        backbone: the exported backbone file (None on ranks other than 0).
        model: the trained backbone + heads (on its device, outside any DDP wrapper).
    """

    run_dir: Path
    steps: int
    losses: dict[str, float]
    checkpoint: Path | None
    backbone: Path | None
    model: PretrainModel


def pretrain(
    config: PretrainConfig, data_dir: str | os.PathLike[str], run_dir: str | os.PathLike[str], *, resume: bool = False
) -> PretrainResult:
    """Pretrain a 3D backbone on the shards in ``data_dir``, writing the run to ``run_dir``."""
    ctx = ddp.init_distributed(config.run.device)
    try:
        return _pretrain(config, Path(data_dir), Path(run_dir), resume, ctx)
    finally:
        ddp.close(ctx)


def _pretrain(
    config: PretrainConfig, data_dir: Path, run_dir: Path, resume: bool, ctx: ddp.DistContext
) -> PretrainResult:
    index = load_index(data_dir)
    preflight_shards(index)
    summary = describe_data(data_dir, index=index)
    config = resolve_for_data(config, summary)
    saved = _open_run(run_dir, config, resume, ctx)
    seed_everything(config.run.seed)
    model = build_model(config, summary).to(ctx.device)
    loader = build_loader(data_dir, config.data, seed=config.run.seed, rank=ctx.rank, world_size=ctx.world_size,
                          index=index)
    steps_per_epoch = ddp.min_over_ranks(len(loader), ctx)
    total_steps = config.optim.epochs * steps_per_epoch
    last_step = min(total_steps, config.run.max_steps or total_steps)
    optimizer = build_optimizer(model, config.optim)
    scheduler = build_scheduler(optimizer, config.optim, total_steps)
    amp = amp_setup(config.optim.amp, ctx.device)
    start = restore_training_state(saved, model, optimizer, scheduler, amp) if saved else Position()
    net = ddp.wrap_model(model, ctx, find_unused_parameters=not config.loss.uses_image_head)
    metrics = None
    if ctx.is_main:
        save_resolved_config(config, run_dir / "config.yaml")
        metrics = MetricsLog(run_dir / "metrics.csv", resume_step=start.step if saved else None)
    logger.info("pretraining %s: %d steps per epoch, steps %d..%d of %d", config.model.backbone,
                steps_per_epoch, start.step, last_step, total_steps)

    def checkpoint(position: Position) -> dict[str, Any]:
        check_finite_parameters([model], position.step)  # on every rank, so all stop together
        rng = ddp.gather_objects(capture_rng(), ctx)  # every rank's RNG, so each resumes its own
        state = training_state(model, optimizer, scheduler, amp, config, summary, position, rng)
        if ctx.is_main:
            save_checkpoint(state, run_dir, keep_last=config.run.keep_last, modules=[model])
        ddp.barrier(ctx)
        return state

    step, losses, state = start.step, {}, saved
    meter, rates = WindowMeter(), {}
    bar = progress_bar(total=last_step, initial=step, unit="step", desc="pretrain", enabled=ctx.is_main and config.run.progress)
    for epoch in range(start.epoch, config.optim.epochs):
        if step >= last_step:
            break
        loader.dataset.set_epoch(epoch)
        resuming = saved is not None and epoch == start.epoch
        skip = start.step_in_epoch if resuming else 0
        batches = _epoch_batches(loader, skip, saved["rng"][ctx.rank] if resuming else None)
        for step_in_epoch in range(skip + 1, steps_per_epoch + 1):
            tic = time.perf_counter()
            batch = next(batches).to(ctx.device)
            wait = time.perf_counter() - tic
            terms = train_step(net, batch, config=config, optimizer=optimizer, scheduler=scheduler, amp=amp, ctx=ctx,
                               step=step + 1)
            step += 1
            values = terms.values()
            meter.update(values, samples=len(batch.current.sample_tokens), wait_s=wait)
            if config.run.record_samples:
                _record_samples(run_dir, ctx.rank, epoch, batch)
            if step % config.run.log_every == 0 or step == last_step:
                losses, rates = _log_window(meter, metrics, ctx, step=step, epoch=epoch, lr=scheduler.get_last_lr()[0])
            bar.set_postfix({**{k: f"{v:.3f}" for k, v in values.items()}, **rates}, refresh=False)
            bar.update(1)
            if step % config.run.checkpoint_every == 0 or step == last_step:
                state = checkpoint(_position(step, epoch, step_in_epoch, steps_per_epoch))
            if step >= last_step:
                break
    bar.close()
    if metrics is not None:
        metrics.close()
    # The last step always checkpoints; `state` is still the resumed one only when no step was left.
    if state is None or state["step"] != step:
        raise CheckpointError(f"internal: no checkpoint of the final step {step}; resume the run with --resume")
    backbone = save_backbone(backbone_record(state), run_dir / "backbone.pt") if ctx.is_main else None
    ddp.barrier(ctx)
    final = latest_checkpoint(run_dir) if ctx.is_main else None
    return PretrainResult(run_dir, step, losses, final, backbone, model)


def _open_run(run_dir: Path, config: PretrainConfig, resume: bool, ctx: ddp.DistContext) -> dict[str, Any] | None:
    """The checkpoint to resume from (checked against the config), or None for a fresh run."""
    latest = latest_checkpoint(run_dir)
    if not resume:
        if latest is not None:
            raise CheckpointError(
                f"{run_dir} already holds checkpoints (newest {latest.name}); pass --resume to continue that run, "
                "or choose another --out"
            )
        return None
    if latest is None:
        raise CheckpointError(f"--resume given but {run_dir} holds no checkpoint; drop --resume to start a new run")
    state = load_checkpoint(latest)
    check_resumable(state, config, ctx.world_size)
    logger.info("resuming from %s (step %d)", latest, state["step"])
    return state


def _epoch_batches(loader: DataLoader, skip: int, rng: dict[str, Any] | None) -> Iterator[TripletBatch]:
    """This epoch's batches after the first ``skip``; with ``rng``, RNG states as they were at the checkpoint.

    The restore point matters: a checkpoint taken at an epoch end was taken before this epoch's
    iterator existed, one taken mid-epoch after ``skip`` batches had been drawn from it.
    """
    if rng is not None and skip == 0:
        restore_rng(rng)
    batches = iter(loader)
    for _ in range(skip):
        next(batches)
    if rng is not None and skip > 0:
        restore_rng(rng)
    return batches


def _position(step: int, epoch: int, step_in_epoch: int, steps_per_epoch: int) -> Position:
    """Where to continue after ``step``; a finished epoch continues at the start of the next."""
    if step_in_epoch >= steps_per_epoch:
        return Position(step, epoch + 1, 0)
    return Position(step, epoch, step_in_epoch)


def _log_window(
    meter: WindowMeter, metrics: MetricsLog | None, ctx: ddp.DistContext, *, step: int, epoch: int, lr: float
) -> tuple[dict[str, float], dict[str, str]]:
    """Average the window over the ranks, append a metrics row (rank 0) and start a new window.

    Returns the window's mean losses and the throughput fields shown on the progress bar.
    """
    losses = ddp.mean_over_ranks(meter.means(), ctx)
    samples_per_s, wait_share = meter.rates(ctx.world_size)
    if metrics is not None:
        row: dict[str, float | int | None] = {f"loss_{k}": v for k, v in losses.items()}
        row.update(step=step, epoch=epoch, lr=lr, samples_per_s=samples_per_s, data_wait_share=wait_share)
        metrics.append(row)
    meter.reset()
    return losses, {"smp/s": f"{samples_per_s:.1f}", "wait": f"{wait_share:.0%}"}


def _record_samples(run_dir: Path, rank: int, epoch: int, batch: TripletBatch) -> None:
    """Append "epoch token" lines for the batch's samples to samples/rank-R.txt."""
    path = run_dir / "samples" / f"rank-{rank}.txt"
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as handle:
        handle.writelines(f"{epoch} {token}\n" for token in batch.current.sample_tokens)
