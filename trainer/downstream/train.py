"""`train_downstream`: linear probing and fine-tuning of a (pretrained or random) backbone, one loop.

Protocol (paper Sec. 5.1; ANCHORS.md): AdamW with the head at lr 0.01 and the backbone at 0.001, one
OneCycle schedule over ``optim.epochs * ceil(train scans / batch)`` steps, cross-entropy (+ Lovasz-
softmax when fine-tuning), BatchNorm momentum 0.02 while fine-tuning. Linear probing trains the head
only; its backbone is frozen and stays in eval mode throughout (`model.SegmentationModel`).

Run folder::

    <run>/config.yaml     the resolved DownstreamConfig
    <run>/portion.txt     the training scans, one token a line (``--portion-file`` takes it back)
    <run>/metrics.csv     step, epoch, lr_head, lr_backbone, loss_ce, loss_lovasz, loss_total, accuracy
    <run>/tensorboard/    the same rows as TensorBoard scalars (only where the package is installed)
    <run>/model.pt        see checkpoint.py (written at the end)

Evaluation is an explicit later call (`evaluate.evaluate_model`, ``superflow-train evaluate``).
"""

from __future__ import annotations

import csv
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.optim import AdamW
from torch.optim.lr_scheduler import OneCycleLR

from superflow.schemas.config import config_to_dict, save_resolved_config
from superflow.schemas.progress import progress_bar
from superflow.trainer.downstream.batching import IGNORE_TARGET, CachedForward, LiveForward
from superflow.trainer.downstream.checkpoint import MODEL_FILE, save_segmentation, segmentation_record
from superflow.trainer.downstream.config import DEFAULT_INTENSITY_SCALE, DownstreamConfig, check_mode
from superflow.trainer.downstream.model import InitRecord, SegmentationModel, build_backbone_from_init, set_bn_momentum
from superflow.trainer.downstream.scans import ScanIndex, ScanReader, load_scan_index
from superflow.trainer.downstream.selection import (
    ScanSelection,
    default_split_file,
    select_scans,
    selection_record,
    write_run_portion,
)
from superflow.trainer.errors import CheckpointError, NonFiniteLossError
from superflow.trainer.eval.lovasz import lovasz_softmax
from superflow.trainer.pretrain.checkpoint import seed_everything
from superflow.trainer.pretrain.distributed import resolve_device
from superflow.trainer.pretrain.metrics_log import open_tensorboard

logger = logging.getLogger(__name__)

METRIC_COLUMNS = ("step", "epoch", "lr_head", "lr_backbone", "loss_ce", "loss_lovasz", "loss_total", "accuracy")


@dataclass(frozen=True)
class DownstreamResult:
    """What a finished run leaves: the run folder, ``model.pt``, steps done, last losses, the scans used."""

    run_dir: Path
    model_path: Path
    steps: int
    losses: dict[str, float]
    selection: ScanSelection
    init: InitRecord


def segmentation_loss(logits: Tensor, targets: Tensor, *, lovasz: bool, ce_weight: float = 1.0,
                      lovasz_weight: float = 1.0) -> dict[str, Tensor]:
    """Cross-entropy (+ Lovasz-softmax, Berman et al. 2018) over the labelled points.

    Args:
        logits: (N, C) float per-point logits.
        targets: (N,) int64 class column, `IGNORE_TARGET` for unlabelled points.
        lovasz: add the Lovasz term.
    Returns:
        ``{"ce", "lovasz" (if on), "total"}`` scalar tensors; 0 (on the graph) when no point is labelled.
    """
    labelled = targets != IGNORE_TARGET
    if not bool(labelled.any()):
        zero = logits.sum() * 0.0
        return {"ce": zero, "total": zero}
    terms = {"ce": F.cross_entropy(logits[labelled], targets[labelled])}
    total = ce_weight * terms["ce"]
    if lovasz:
        terms["lovasz"] = lovasz_softmax(torch.softmax(logits, dim=1), targets, ignore_index=IGNORE_TARGET)
        total = total + lovasz_weight * terms["lovasz"]
    terms["total"] = total
    return terms


def build_model(config: DownstreamConfig, mode: str, init: str | Path, num_classes: int) -> tuple[SegmentationModel, InitRecord]:
    """The backbone from ``init`` plus a fresh head; frozen for linear probing."""
    backbone, voxel, recorded_scale, record = build_backbone_from_init(init, config.model)
    scale = config.data.intensity_scale or recorded_scale or DEFAULT_INTENSITY_SCALE
    model = SegmentationModel(backbone, num_classes, voxel=voxel, intensity_scale=scale, frozen=mode == "linear_probe",
                              head_norm=config.model.head_norm)
    if mode == "finetune":
        set_bn_momentum(model.backbone, config.model.bn_momentum)
    return model, record


def train_downstream(
    config: DownstreamConfig,
    data_dir: str | os.PathLike[str],
    run_dir: str | os.PathLike[str],
    *,
    mode: str,
    init: str | Path,
    split_file: str | os.PathLike[str] | None = None,
    portion_file: str | os.PathLike[str] | None = None,
) -> DownstreamResult:
    """Linear-probe (``mode="linear_probe"``) or fine-tune (``"finetune"``) on the scans of ``data_dir``.

    Args:
        config: the resolved config.
        data_dir: a pipeline shard folder or a ``superflow-pipeline scans`` folder.
        run_dir: the run folder (must not hold a model.pt yet).
        mode: ``"linear_probe"`` or ``"finetune"``.
        init: an exported backbone (``backbone.pt`` or its pretraining run folder) or ``"random"``.
        split_file: the label-splits file; default ``<data>/label_splits.json``, the stride lists in
            ``portions/`` beside it (see `selection`).
        portion_file: a list of the training scans to use instead of the rule's (``data.fraction`` names
            its portion).
    """
    check_mode(config, mode)
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    if (run_dir / MODEL_FILE).exists():
        raise CheckpointError(f"{run_dir} already holds {MODEL_FILE}; choose another --out (or delete the run)")
    index = load_scan_index(data_dir)
    split_path = Path(split_file) if split_file is not None else default_split_file(data_dir, run_dir)
    selection = select_scans(index, val_scenes=config.data.val_scenes, fraction=config.data.fraction,
                             split_file=split_path, seed=config.data.split_seed, rule=config.data.portion_rule,
                             portion_file=Path(portion_file) if portion_file is not None else None)
    seed_everything(config.run.seed)
    device = resolve_device(config.run.device, 0)
    model, record = build_model(config, mode, init, index.num_classes)
    model.to(device)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_resolved_config(config, run_dir / "config.yaml")
    write_run_portion(selection, run_dir, index.dataset)
    steps, losses = _fit(model, config, mode, index, selection, device, run_dir)
    data = {"root": str(data_dir), "dataset": index.dataset, **selection_record(selection)}
    state = segmentation_record(model, mode=mode, init=record, class_names=index.class_names,
                                config=config_to_dict(config), data=data, steps=steps, losses=losses)
    path = save_segmentation(state, run_dir / MODEL_FILE)
    return DownstreamResult(run_dir, path, steps, losses, selection, record)


def build_optimization(model: SegmentationModel, config: DownstreamConfig, total_steps: int) -> tuple[AdamW, OneCycleLR]:
    """AdamW over the head (and an unfrozen backbone) at their own lrs; one OneCycle over ``total_steps``.

    Only the learning rate cycles (cycle_momentum=False), as in pretraining; each group peaks at its lr.
    """
    groups = model.trainable_groups(config.optim.head_lr, config.optim.backbone_lr)
    optimizer = AdamW(groups, weight_decay=config.optim.weight_decay)
    scheduler = OneCycleLR(optimizer, max_lr=[g["lr"] for g in groups], total_steps=total_steps,
                           pct_start=config.optim.pct_start, div_factor=config.optim.div_factor,
                           final_div_factor=config.optim.final_div_factor, cycle_momentum=False)
    return optimizer, scheduler


def _fit(model: SegmentationModel, config: DownstreamConfig, mode: str, index: ScanIndex, selection: ScanSelection,
         device: torch.device, run_dir: Path) -> tuple[int, dict[str, float]]:
    """The training loop; returns (steps done, the last logged window's mean losses)."""
    reader = ScanReader(index)
    forward = CachedForward(model, reader, device) if config.run.cache_features else \
        LiveForward(model, reader, config.data.augment, device)
    tokens = [ref.token for ref in selection.train]
    batch = config.data.batch_size
    steps_per_epoch = math.ceil(len(tokens) / batch)
    total_steps = config.optim.epochs * steps_per_epoch
    last_step = min(total_steps, config.run.max_steps or total_steps)
    optimizer, scheduler = build_optimization(model, config, total_steps)
    use_lovasz = config.loss.uses_lovasz(mode)
    log = MetricsCsv(run_dir / "metrics.csv")
    window: dict[str, list[float]] = {}
    logger.info("%s: %d training scans, %d steps per epoch, %d of %d steps, lovasz %s", mode, len(tokens),
                steps_per_epoch, last_step, total_steps, use_lovasz)
    step, losses = 0, {}
    bar = progress_bar(total=last_step, unit="step", desc=mode, enabled=config.run.progress)
    while step < last_step:
        epoch = step // steps_per_epoch
        rng = np.random.default_rng([config.run.seed, epoch])
        order = [tokens[i] for i in rng.permutation(len(tokens))]
        model.train()  # a frozen backbone stays in eval mode (SegmentationModel.train)
        for start in range(0, len(order), batch):
            logits, targets = forward(order[start:start + batch], rng)
            terms = segmentation_loss(logits, targets, lovasz=use_lovasz, ce_weight=config.loss.ce_weight,
                                      lovasz_weight=config.loss.lovasz_weight)
            _optimizer_step(terms["total"], optimizer, scheduler, config.optim.grad_clip_norm, step + 1)
            step += 1
            _accumulate(window, terms, logits, targets)
            bar.update(1)
            if step % config.run.log_every == 0 or step == last_step:
                losses = {k: float(np.mean(v)) for k, v in window.items()}
                lrs = scheduler.get_last_lr()
                log.append(step=step, epoch=epoch, lr_head=lrs[0], lr_backbone=lrs[1] if len(lrs) > 1 else None, **losses)
                bar.set_postfix({k: f"{v:.3f}" for k, v in losses.items()}, refresh=False)
                window = {}
            if step >= last_step:
                break
    bar.close()
    log.close()
    model.eval()
    return step, losses


def _optimizer_step(loss: Tensor, optimizer: AdamW, scheduler: OneCycleLR, clip: float | None, step: int) -> None:
    """Backward, clip, update, advance the schedule; a non-finite loss stops the run before any update."""
    if not bool(torch.isfinite(loss)):
        raise NonFiniteLossError(f"step {step}: the loss is {float(loss)}; lower optim.head_lr / optim.backbone_lr "
                                 "or check the data")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if clip is not None:
        params = [p for group in optimizer.param_groups for p in group["params"]]
        torch.nn.utils.clip_grad_norm_(params, clip)
    optimizer.step()
    scheduler.step()


def _accumulate(window: dict[str, list[float]], terms: dict[str, Tensor], logits: Tensor, targets: Tensor) -> None:
    for name, value in terms.items():
        window.setdefault(f"loss_{name}", []).append(float(value.detach()))
    labelled = targets != IGNORE_TARGET
    if bool(labelled.any()):
        correct = (logits.detach()[labelled].argmax(dim=1) == targets[labelled]).float().mean()
        window.setdefault("accuracy", []).append(float(correct))


class MetricsCsv:
    """``metrics.csv``: one row per logged window, written and flushed at once.

    Args:
        path: the file.
        columns: its header (default: linear probing / fine-tuning's `METRIC_COLUMNS`).
        resume_at: continuing a run from the checkpoint of this step: the rows up to it are kept, later
            ones (logged after that checkpoint, to be redone) dropped; None starts a new file.
    """

    def __init__(self, path: Path, columns: tuple[str, ...] = METRIC_COLUMNS, *, resume_at: int | None = None) -> None:
        self.path, self.columns = path, tuple(columns)
        kept: list[list[str]] = []
        if resume_at is not None and path.is_file():
            with path.open(newline="", encoding="utf-8") as handle:
                rows = list(csv.reader(handle))
            if rows and tuple(rows[0]) != self.columns:
                raise CheckpointError(f"{path}: columns {rows[0]} differ from {list(self.columns)}; move it away to resume")
            kept = [row for row in rows[1:] if row and int(row[0]) <= resume_at]
        with path.open("w", newline="", encoding="utf-8") as handle:
            csv.writer(handle).writerows([list(self.columns), *kept])
        self.tensorboard = open_tensorboard(path.parent)

    def append(self, **row: float | int | None) -> None:
        unknown = set(row) - set(self.columns)
        if unknown:
            raise KeyError(f"metrics row has unknown columns {sorted(unknown)}; known: {self.columns}")
        cells = ["" if row.get(k) is None else (str(row[k]) if isinstance(row[k], int) else f"{row[k]:.6g}")
                 for k in self.columns]
        with self.path.open("a", newline="", encoding="utf-8") as handle:
            csv.writer(handle).writerow(cells)
        if self.tensorboard is not None:
            self.tensorboard.add_row(row)

    def close(self) -> None:
        if self.tensorboard is not None:
            self.tensorboard.close()
