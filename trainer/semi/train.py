"""`train_semi`: LaserMix semi-supervised fine-tuning with a mean teacher (Kong et al., CVPR 2023).

The labelled scans are the label-fraction split of the fine-tuning protocol (`downstream.selection`,
the same ``label_splits.json``); every other training scan is unlabelled (its labels are never used
for training; they only feed the logged ``pseudo_accuracy`` diagnostic). One step, after
``lasermix.py`` / ``semi_base.py`` (ROBUSTNESS.md section 2):

1. B labelled and B unlabelled scans, each augmented (rotation, flips, scaling: ``data.augment``);
2. the forwards, each batch on its own and in LaserMix's order, so every one normalises with its own
   BatchNorm batch statistics and updates the running ones in that order: student(labelled),
   teacher(unlabelled) -> pseudo labels (`teacher.pseudo_labels`, ``semi.pseudo_threshold``),
   teacher(labelled), student(unlabelled), student(mixed). The teacher runs in train mode under
   ``no_grad`` (mmengine's loop puts the whole semi model in train mode every iteration, which undoes
   the teacher's ``freeze``): batch statistics, and its own running statistics move with its forwards;
3. each labelled scan i is LaserMix-ed with unlabelled scan i (`mixing.mix_pair`, A areas drawn from
   ``semi.num_areas``), giving the 2B mixed scans of the last forward (ground truth + pseudo labels);
4. loss = sup_weight * (CE + w * Lovasz on the labelled scans) + unsup_weight * (CE + w * Lovasz on the
   mixed scans) + mt_weight * MSE(softmax student, softmax teacher) over the labelled and unlabelled
   scans (`teacher.consistency_mse`; mean over points and classes). w = ``semi.lovasz_weight`` (by
   dataset: 2 nuScenes, 0 SemanticKITTI = CE only, the term not computed; CE weight ``loss.ce_weight``).
   No loss on the plain unlabelled scans;
5. AdamW + OneCycle step (the fine-tuning optimiser, `downstream.train.build_optimization`), then the
   teacher's EMA update (parameters only, ``semi.ema_momentum``).

An epoch is one pass over the unlabelled scans; the labelled ones cycle (a fresh permutation per
cycle). Every batch and augmentation is drawn from ``(run.seed, step)``, so a resumed run (``--resume``
from ``<run>/checkpoints/``) takes the same batches as an uninterrupted one. ``model.pt`` holds the
**teacher** (``mode: "semi"``): ``superflow-train evaluate --model RUN`` scores the teacher, as LaserMix
infers with it. metrics.csv columns: `SEMI_COLUMNS`.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.optim import AdamW
from torch.optim.lr_scheduler import OneCycleLR

from superflow.schemas.config import config_to_dict, save_resolved_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.batching import IGNORE_TARGET, ScanBatch, collate_scans
from superflow.trainer.downstream.checkpoint import MODEL_FILE, save_segmentation, segmentation_record
from superflow.trainer.downstream.config import SegLossConfig, SemiConfig, SemiDefaults
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.selection import (
    ScanSelection,
    default_split_file,
    select_scans,
    selection_record,
    write_run_portion,
)
from superflow.trainer.downstream.train import (
    DownstreamResult, MetricsCsv, _optimizer_step, build_model, build_optimization, segmentation_loss,
)
from superflow.trainer.errors import CheckpointError
from superflow.trainer.pretrain.checkpoint import (
    capture_rng, latest_checkpoint, restore_rng, save_checkpoint, seed_everything,
)
from superflow.trainer.pretrain.distributed import resolve_device
from superflow.trainer.semi.checkpoint import (
    SEMI_CHECKPOINT_FORMAT, SEMI_CHECKPOINT_VERSION, check_resumable, load_semi_checkpoint,
)
from superflow.trainer.semi.mixing import mix_pair
from superflow.trainer.semi.teacher import consistency_mse, ema_update, make_teacher, pseudo_labels

logger = logging.getLogger(__name__)

SEMI_MODE = "semi"
SEMI_COLUMNS = (
    "step", "epoch", "lr_head", "lr_backbone", "loss_sup_ce", "loss_sup_lovasz", "loss_mix_ce", "loss_mix_lovasz",
    "loss_mt", "loss_total", "accuracy", "pseudo_kept", "pseudo_accuracy",
)


def batch_tokens(labelled: Sequence[str], unlabelled: Sequence[str], *, step: int, batch: int,
                 seed: int) -> tuple[list[str], list[str]]:
    """The (labelled, unlabelled) scan tokens of ``step``, a pure function of (seed, step).

    Unlabelled: epoch ``e = step // ceil(U / batch)`` walks a permutation drawn from (seed, e). Labelled:
    position ``step * batch + j`` of an endless stream of permutations, one per pass (cycle) over them.
    """
    per_epoch = math.ceil(len(unlabelled) / batch)
    epoch, k = divmod(step, per_epoch)
    order = np.random.default_rng([seed, epoch, 1]).permutation(len(unlabelled))
    unl = [unlabelled[i] for i in order[k * batch:(k + 1) * batch]]
    lab = []
    for position in range(step * batch, step * batch + len(unl)):
        cycle, at = divmod(position, len(labelled))
        lab.append(labelled[int(np.random.default_rng([seed, cycle, 2]).permutation(len(labelled))[at])])
    return lab, unl


def semi_step(student: SegmentationModel, teacher: SegmentationModel, sup: ScanBatch, uns: ScanBatch, *,
              config: SemiConfig, num_areas: int, settings: SemiDefaults) -> tuple[dict[str, Tensor], dict[str, float]]:
    """The loss terms of one step (steps 2-4 of the module docstring) and its diagnostics.

    Args:
        settings: the resolved per-dataset settings (`SemiSlice.resolved`).
    """
    logits = student(sup.xyz, sup.intensity, sup.offsets)
    with torch.no_grad():
        teacher_uns = teacher(uns.xyz, uns.intensity, uns.offsets)
        teacher_sup = teacher(sup.xyz, sup.intensity, sup.offsets)
    pseudo, _ = pseudo_labels(teacher_uns, settings.pseudo_threshold)
    logits_uns = student(uns.xyz, uns.intensity, uns.offsets)
    mixed = _mix(sup, uns, pseudo, num_areas, settings.pitch_deg)
    mix_logits = student(mixed.xyz, mixed.intensity, mixed.offsets)
    weights = {"lovasz": settings.lovasz_weight > 0, "ce_weight": config.loss.ce_weight,
               "lovasz_weight": settings.lovasz_weight}
    sup_terms = segmentation_loss(logits, sup.targets, **weights)
    mix_terms = segmentation_loss(mix_logits, mixed.targets, **weights)
    mt = consistency_mse(torch.cat([logits, logits_uns]), torch.cat([teacher_sup, teacher_uns]))
    total = (config.semi.sup_weight * sup_terms["total"] + config.semi.unsup_weight * mix_terms["total"]
             + settings.mt_weight * mt)
    terms = {f"sup_{k}": v for k, v in sup_terms.items() if k != "total"}
    terms.update({f"mix_{k}": v for k, v in mix_terms.items() if k != "total"})
    terms.update(mt=mt, total=total)
    kept = pseudo > 0
    truth = uns.label
    diagnostics = {"pseudo_kept": float(kept.float().mean())}
    scored = kept & (truth > 0)
    if bool(scored.any()):
        diagnostics["pseudo_accuracy"] = float((pseudo[scored] == truth[scored]).float().mean())
    labelled = sup.targets != IGNORE_TARGET
    if bool(labelled.any()):
        diagnostics["accuracy"] = float((logits.detach()[labelled].argmax(1) == sup.targets[labelled]).float().mean())
    return terms, diagnostics


def check_semi_loss(config: SemiConfig) -> None:
    """Semi's Lovasz weight is ``semi.lovasz_weight`` (by dataset); refuse the fine-tuning keys that would be ignored."""
    if config.loss.lovasz is not None or config.loss.lovasz_weight != SegLossConfig.lovasz_weight:
        raise ConfigError("semi takes its Lovasz weight from semi.lovasz_weight (LaserMix's per dataset: nuScenes 2, "
                          "SemanticKITTI 0 = CE only), not loss.lovasz / loss.lovasz_weight: drop those and set "
                          "semi.lovasz_weight=W instead")


def _mix(sup: ScanBatch, uns: ScanBatch, pseudo: Tensor, num_areas: int, pitch_deg: tuple[float, float]) -> ScanBatch:
    """2B LaserMix scans: mix1 of every pair, then mix2 of every pair (labels: ground truth + pseudo)."""
    first, second = [], []
    u0 = int(uns.offsets[0])
    for i in range(len(uns.tokens)):
        a0, a1 = int(sup.offsets[i]), int(sup.offsets[i + 1])
        b0, b1 = int(uns.offsets[i]), int(uns.offsets[i + 1])
        a = {"xyz": sup.xyz[a0:a1], "intensity": sup.intensity[a0:a1], "label": sup.label[a0:a1]}
        b = {"xyz": uns.xyz[b0:b1], "intensity": uns.intensity[b0:b1], "label": pseudo[b0 - u0:b1 - u0]}
        mix1, mix2 = mix_pair(a, b, num_areas, pitch_deg)
        first.append(mix1)
        second.append(mix2)
    parts = first + second
    sizes = torch.tensor([len(p["label"]) for p in parts], dtype=torch.int64, device=sup.xyz.device)
    offsets = torch.cat([sizes.new_zeros(1), torch.cumsum(sizes, 0)])
    tokens = [f"mix{j}:{t}" for j in (1, 2) for t in uns.tokens]
    return ScanBatch(tokens, torch.cat([p["xyz"] for p in parts]), torch.cat([p["intensity"] for p in parts]),
                     torch.cat([p["label"] for p in parts]), offsets)


def split_labelled(selection: ScanSelection) -> tuple[list[str], list[str]]:
    """(labelled, unlabelled) training tokens: the fraction's scans and the rest of the training universe."""
    labelled = [r.token for r in selection.train]
    chosen = set(labelled)
    unlabelled = [r.token for r in selection.universe if r.token not in chosen]
    if not unlabelled:
        raise ConfigError(f"data.fraction={selection.fraction} labels every training scan: semi-supervised training "
                          "needs unlabelled scans; use a fraction below 1 (e.g. --fraction 0.01) or `finetune`")
    return labelled, unlabelled


def train_semi(config: SemiConfig, data_dir: str | os.PathLike[str], run_dir: str | os.PathLike[str], *,
               init: str | Path, split_file: str | os.PathLike[str] | None = None,
               portion_file: str | os.PathLike[str] | None = None, resume: bool = False) -> DownstreamResult:
    """LaserMix + mean-teacher fine-tuning (module docstring); ``model.pt`` holds the teacher.

    Args:
        config: the resolved config.
        data_dir: a pipeline shard folder or a ``superflow-pipeline scans`` folder.
        run_dir: the run folder (no model.pt yet; with ``resume``, its newest checkpoint is continued).
        init: an exported backbone (``backbone.pt`` or its pretraining run folder) or ``"random"``.
        split_file: the label-splits file; default ``<data>/label_splits.json`` (`downstream.selection`).
        portion_file: a list of the labelled training scans instead of the rule's.
        resume: continue from ``<run>/checkpoints/`` (a fresh start when there is none).
    """
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    if config.run.cache_features:
        raise ConfigError("run.cache_features is for linear-probe only (a frozen backbone); semi fine-tunes it")
    if (run_dir / MODEL_FILE).exists():
        raise CheckpointError(f"{run_dir} already holds {MODEL_FILE}: the run is finished; choose another --out")
    checkpoint = latest_checkpoint(run_dir)
    if checkpoint is not None and not resume:
        raise CheckpointError(f"{run_dir} holds checkpoint {checkpoint.name}: pass --resume, or choose another --out")
    check_semi_loss(config)
    index = load_scan_index(data_dir)
    settings = config.semi.resolved(index.dataset)
    if config.loss.ce_weight == 0 and settings.lovasz_weight == 0:
        raise ConfigError("loss.ce_weight=0 with semi.lovasz_weight=0 leaves no supervised loss; raise one of them")
    split_path = Path(split_file) if split_file is not None else default_split_file(data_dir, run_dir)
    selection = select_scans(index, val_scenes=config.data.val_scenes, fraction=config.data.fraction,
                             split_file=split_path, seed=config.data.split_seed, rule=config.data.portion_rule,
                             portion_file=Path(portion_file) if portion_file is not None else None)
    labelled, unlabelled = split_labelled(selection)
    seed_everything(config.run.seed)
    device = resolve_device(config.run.device, 0)
    student, record = build_model(config, "finetune", init, index.num_classes)
    student.to(device)
    teacher = make_teacher(student)
    run_dir.mkdir(parents=True, exist_ok=True)
    save_resolved_config(config, run_dir / "config.yaml")
    write_run_portion(selection, run_dir, index.dataset)
    total_steps = config.optim.epochs * math.ceil(len(unlabelled) / config.data.batch_size)
    optimizer, scheduler = build_optimization(student, config, total_steps)
    parts = _Parts(student, teacher, optimizer, scheduler)
    start = _restore(checkpoint, parts, config) if checkpoint is not None else 0
    last = min(total_steps, config.run.max_steps or total_steps)
    logger.info("semi: %d labelled + %d unlabelled scans, %s, steps %d..%d of %d",
                len(labelled), len(unlabelled), settings, start, last, total_steps)
    log = MetricsCsv(run_dir / "metrics.csv", SEMI_COLUMNS, resume_at=start if checkpoint is not None else None)
    try:
        losses = _fit(parts, config, ScanReader(index), labelled, unlabelled, steps=(start, last), device=device,
                      settings=settings, log=log, run_dir=run_dir)
    finally:
        log.close()
    teacher.eval()
    data = {"root": str(data_dir), "dataset": index.dataset, **selection_record(selection),
            "num_unlabelled_scans": len(unlabelled)}
    model_state = segmentation_record(teacher, mode=SEMI_MODE, init=record, class_names=index.class_names,
                                      config=config_to_dict(config), data=data, steps=last, losses=losses)
    path = save_segmentation(model_state, run_dir / MODEL_FILE)
    return DownstreamResult(run_dir, path, last, losses, selection, record)


@dataclass(eq=False)
class _Parts:
    """What a checkpoint saves and restores."""

    student: SegmentationModel
    teacher: SegmentationModel
    optimizer: AdamW
    scheduler: OneCycleLR


def _fit(parts: _Parts, config: SemiConfig, reader: ScanReader, labelled: Sequence[str], unlabelled: Sequence[str], *,
         steps: tuple[int, int], device: torch.device, settings: SemiDefaults, log: MetricsCsv,
         run_dir: Path) -> dict[str, float]:
    """Steps ``steps[0]..steps[1] - 1`` (module docstring); returns the last logged window's means."""
    start, last = steps
    window: dict[str, list[float]] = {}
    losses: dict[str, float] = {}
    per_epoch = math.ceil(len(unlabelled) / config.data.batch_size)
    parts.student.train()
    parts.teacher.train()  # as in LaserMix (module docstring, step 2); its running statistics are its own (no EMA)
    for step in range(start, last):
        lab, unl = batch_tokens(labelled, unlabelled, step=step, batch=config.data.batch_size, seed=config.run.seed)
        rng = np.random.default_rng([config.run.seed, step, 3])
        sup = collate_scans([reader.read(t) for t in lab], augment=config.data.augment, rng=rng).to(device)
        uns = collate_scans([reader.read(t) for t in unl], augment=config.data.augment, rng=rng).to(device)
        areas = int(rng.choice(np.asarray(config.semi.num_areas)))
        terms, diagnostics = semi_step(parts.student, parts.teacher, sup, uns, config=config, num_areas=areas,
                                       settings=settings)
        _optimizer_step(terms["total"], parts.optimizer, parts.scheduler, config.optim.grad_clip_norm, step + 1)
        ema_update(parts.teacher, parts.student, config.semi.ema_momentum)
        for name, value in terms.items():
            window.setdefault(f"loss_{name}", []).append(float(value.detach()))
        for name, number in diagnostics.items():
            window.setdefault(name, []).append(number)
        done = step + 1
        if done % config.run.log_every == 0 or done == last:
            losses = {k: float(np.mean(v)) for k, v in window.items()}
            lrs = parts.scheduler.get_last_lr()
            log.append(step=done, epoch=step // per_epoch, lr_head=lrs[0], lr_backbone=lrs[1], **losses)
            window = {}
        if done % config.semi.checkpoint_every == 0 and done < last:
            _save(run_dir, done, parts, config)
    return losses


def _restore(checkpoint: Path, parts: _Parts, config: SemiConfig) -> int:
    """Load the checkpoint into ``parts`` (and the RNGs); returns its step."""
    state = load_semi_checkpoint(checkpoint)
    check_resumable(state["config"], config_to_dict(config), checkpoint)
    parts.student.load_state_dict(state["student"])
    parts.teacher.load_state_dict(state["teacher"])
    parts.optimizer.load_state_dict(state["optimizer"])
    parts.scheduler.load_state_dict(state["scheduler"])
    restore_rng(state["rng"])
    logger.info("resuming from %s (step %d)", checkpoint, int(state["step"]))
    return int(state["step"])


def _save(run_dir: Path, step: int, parts: _Parts, config: SemiConfig) -> None:
    state = {
        "format": SEMI_CHECKPOINT_FORMAT, "format_version": SEMI_CHECKPOINT_VERSION, "step": step,
        "student": parts.student.state_dict(), "teacher": parts.teacher.state_dict(),
        "optimizer": parts.optimizer.state_dict(), "scheduler": parts.scheduler.state_dict(), "rng": capture_rng(),
        "config": config_to_dict(config),
    }
    save_checkpoint(state, run_dir, keep_last=config.semi.keep_last, modules=[parts.student, parts.teacher])
