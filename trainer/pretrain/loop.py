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

from torch import nn
from torch.optim import AdamW
from torch.optim.lr_scheduler import OneCycleLR
from torch.utils.data import DataLoader

from superflow.schemas.config import save_resolved_config
from superflow.schemas.progress import progress_bar
from superflow.trainer.data.batch import TripletBatch
from superflow.trainer.data.index import load_index
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import DataSummary, describe_data
from superflow.trainer.errors import CheckpointError
from superflow.trainer.pretrain import distributed as ddp
from superflow.trainer.pretrain.build import (
    Amp,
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
    run, saved, start = _set_up(config, data_dir, run_dir, resume, ctx)
    config = run.config  # resolved against the data
    step, losses, state = start.step, {}, saved
    meter, rates = WindowMeter(), {}
    meter.restore(_saved_window(saved, ctx))  # the metrics window open at the checkpoint goes on
    bar = progress_bar(total=run.last_step, initial=step, unit="step", desc="pretrain",
                       enabled=ctx.is_main and config.run.progress)
    for epoch in range(start.epoch, config.optim.epochs):
        if step >= run.last_step:
            break
        done, batches = _epoch_batches(run.loader, epoch, start, saved, ctx)
        for step_in_epoch in range(done + 1, run.steps_per_epoch + 1):
            tic = time.perf_counter()
            batch = next(batches).to(ctx.device)
            wait = time.perf_counter() - tic
            terms = train_step(run.net, batch, config=config, optimizer=run.optimizer, scheduler=run.scheduler,
                               amp=run.amp, ctx=ctx, step=step + 1)
            step += 1
            values = terms.values()
            meter.update(values, samples=len(batch.current.sample_tokens), wait_s=wait)
            if config.run.record_samples:
                _record_samples(run_dir, ctx.rank, epoch, batch)
            if step % config.run.log_every == 0 or step == run.last_step:  # a stop logs the window, open
                lr = run.scheduler.get_last_lr()[0]
                losses, rates = _log_window(meter, run.metrics, ctx, step=step, epoch=epoch, lr=lr,
                                            close=step % config.run.log_every == 0)
            bar.set_postfix({**{k: f"{v:.3f}" for k, v in values.items()}, **rates}, refresh=False)
            bar.update(1)
            if step % config.run.checkpoint_every == 0 or step == run.last_step:
                state = _checkpoint(run, _position(step, epoch, step_in_epoch, run.steps_per_epoch), meter,
                                    run_dir, ctx)
            if step >= run.last_step:
                break
    bar.close()
    return _finish(run, state, step, losses, run_dir, ctx)


@dataclass
class _Run:
    """What the loop trains with, built once by `_set_up`.

    Attributes:
        config: the config resolved against the data (`resolve_for_data`).
        net: ``model``, wrapped in DDP under torchrun.
        last_step: where this invocation stops (``run.max_steps`` or the end of the schedule).
        metrics: the metrics log (None on ranks other than 0).
    """

    config: PretrainConfig
    summary: DataSummary
    model: PretrainModel
    net: nn.Module
    loader: DataLoader
    optimizer: AdamW
    scheduler: OneCycleLR
    amp: Amp
    steps_per_epoch: int
    total_steps: int
    last_step: int
    metrics: MetricsLog | None


def _set_up(
    config: PretrainConfig, data_dir: Path, run_dir: Path, resume: bool, ctx: ddp.DistContext
) -> tuple[_Run, dict[str, Any] | None, Position]:
    """Build everything the loop needs; with ``resume``, restore it from the newest checkpoint.

    Returns:
        (the run, the checkpoint resumed from or None, where to continue).
    """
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
    optimizer = build_optimizer(model, config.optim)
    scheduler = build_scheduler(optimizer, config.optim, total_steps)
    amp = amp_setup(config.optim.amp, ctx.device)
    start = restore_training_state(saved, model, optimizer, scheduler, amp) if saved else Position()
    net = ddp.wrap_model(model, ctx, find_unused_parameters=not config.loss.uses_image_head)
    last_step = min(total_steps, config.run.max_steps or total_steps)
    metrics = None
    if ctx.is_main:
        save_resolved_config(config, run_dir / "config.yaml")
        # A window left open at the checkpoint is logged again when it closes, if any step is left to run.
        reopen = bool(_saved_window(saved, ctx)) and start.step < last_step
        metrics = MetricsLog(run_dir / "metrics.csv", resume_step=start.step if saved else None, reopen=reopen)
    run = _Run(config, summary, model, net, loader, optimizer, scheduler, amp, steps_per_epoch, total_steps,
               last_step, metrics)
    logger.info("pretraining %s: %d steps per epoch, steps %d..%d of %d", config.model.backbone,
                steps_per_epoch, start.step, run.last_step, total_steps)
    return run, saved, start


def _checkpoint(run: _Run, position: Position, meter: WindowMeter, run_dir: Path,
                ctx: ddp.DistContext) -> dict[str, Any]:
    """Checkpoint the run at ``position`` (rank 0 writes, every rank waits); returns the state saved."""
    check_finite_parameters([run.model], position.step)  # on every rank, so all stop together
    rng = ddp.gather_objects(capture_rng(), ctx)  # every rank's RNG, so each resumes its own
    window = ddp.gather_objects(meter.state(), ctx)  # and its open metrics window
    state = training_state(run.model, run.optimizer, run.scheduler, run.amp, run.config, run.summary, position, rng,
                           window)
    if ctx.is_main:
        save_checkpoint(state, run_dir, keep_last=run.config.run.keep_last, modules=[run.model])
    ddp.barrier(ctx)
    return state


def _finish(run: _Run, state: dict[str, Any] | None, step: int, losses: dict[str, float], run_dir: Path,
            ctx: ddp.DistContext) -> PretrainResult:
    """Close the log and export the backbone of the final checkpoint."""
    if run.metrics is not None:
        run.metrics.close()
    # The last step always checkpoints; `state` is still the resumed one only when no step was left.
    if state is None or state["step"] != step:
        raise CheckpointError(f"internal: no checkpoint of the final step {step}; resume the run with --resume")
    backbone = save_backbone(backbone_record(state), run_dir / "backbone.pt") if ctx.is_main else None
    ddp.barrier(ctx)
    final = latest_checkpoint(run_dir) if ctx.is_main else None
    return PretrainResult(run_dir, step, losses, final, backbone, run.model)


# ----- resume: which checkpoint, and where in its epoch the loop continues ---------------------------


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


def _epoch_batches(
    loader: DataLoader, epoch: int, start: Position, saved: dict[str, Any] | None, ctx: ddp.DistContext
) -> tuple[int, Iterator[TripletBatch]]:
    """(batches of ``epoch`` a resumed checkpoint already consumed, an iterator over the rest).

    Only the epoch a run resumes in skips batches and restores this rank's RNG states as they were at
    the checkpoint. The restore point matters: a checkpoint taken at an epoch end was taken before this
    epoch's iterator existed, one taken mid-epoch after ``skip`` batches had been drawn from it.
    """
    loader.dataset.set_epoch(epoch)
    resuming = saved is not None and epoch == start.epoch
    skip = start.step_in_epoch if resuming else 0
    rng = saved["rng"][ctx.rank] if saved is not None and resuming else None
    if rng is not None and skip == 0:
        restore_rng(rng)
    batches = iter(loader)
    for _ in range(skip):
        next(batches)
    if rng is not None and skip > 0:
        restore_rng(rng)
    return skip, batches


def _position(step: int, epoch: int, step_in_epoch: int, steps_per_epoch: int) -> Position:
    """Where to continue after ``step``; a finished epoch continues at the start of the next."""
    if step_in_epoch >= steps_per_epoch:
        return Position(step, epoch + 1, 0)
    return Position(step, epoch, step_in_epoch)


def _saved_window(saved: dict[str, Any] | None, ctx: ddp.DistContext) -> dict[str, Any] | None:
    """This rank's metrics window open at the checkpoint (None when empty, fresh, or an older checkpoint)."""
    windows = saved.get("window") if saved is not None else None
    return windows[ctx.rank] if windows and windows[ctx.rank]["steps"] > 0 else None


def _log_window(
    meter: WindowMeter, metrics: MetricsLog | None, ctx: ddp.DistContext, *, step: int, epoch: int, lr: float,
    close: bool,
) -> tuple[dict[str, float], dict[str, str]]:
    """Average the window over the ranks, append a metrics row (rank 0) and, with ``close``, start a new
    window (a run that stops mid-window logs it and leaves it open: its checkpoint keeps the sums).

    Returns the window's mean losses and the throughput fields shown on the progress bar.
    """
    losses = ddp.mean_over_ranks(meter.means(), ctx)
    samples_per_s, wait_share = meter.rates(ctx.world_size)
    if metrics is not None:
        row: dict[str, float | int | None] = {f"loss_{k}": v for k, v in losses.items()}
        row.update(step=step, epoch=epoch, lr=lr, samples_per_s=samples_per_s, data_wait_share=wait_share)
        metrics.append(row)
    if close:
        meter.reset()
    return losses, {"smp/s": f"{samples_per_s:.1f}", "wait": f"{wait_share:.0%}"}


def _record_samples(run_dir: Path, rank: int, epoch: int, batch: TripletBatch) -> None:
    """Append "epoch token" lines for the batch's samples to samples/rank-R.txt."""
    path = run_dir / "samples" / f"rank-{rank}.txt"
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as handle:
        handle.writelines(f"{epoch} {token}\n" for token in batch.current.sample_tokens)
