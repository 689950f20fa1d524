"""Everything the loop builds before its first step, and the checkpoint dict it saves and restores.

Kept out of `loop.py` so the loop reads as the training procedure and nothing else.
"""

from __future__ import annotations

import logging
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch.optim import AdamW
from torch.optim.lr_scheduler import OneCycleLR

import zarr
import zarr.errors

from superflow.schemas import SHARD
from superflow.schemas.scans import SCANS
from superflow.schemas.config import config_to_dict
from superflow.schemas.errors import ConfigError, SchemaError
from superflow.schemas.spec import ZARR_ID_ATTR, ZARR_VERSION_ATTR, check_identity
from superflow.trainer.data.arrays import NUM_POINT_FEATURES
from superflow.trainer.data.index import DataIndex
from superflow.trainer.data.reader import FEATURES_HINT
from superflow.trainer.data.summary import DataSummary
from superflow.trainer.errors import CheckpointError, TrainerError
from superflow.trainer.pretrain.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
from superflow.trainer.pretrain.model import PretrainModel, scaled_architecture
from superflow.trainer.settings import OptimConfig, PretrainConfig, RESUMABLE_KEYS

logger = logging.getLogger(__name__)

SEMANTIC_HINT = (
    "the temporal objectives (loss.itl, loss.ctl) need semantic superpixels: one class id space shared "
    "by t - dt, t and t + dt. Run `superflow-pipeline run` again with a semantic superpixel backend: "
    "superpixels.backend=onnx with a model from `superflow-pipeline export-vfm`, or "
    "superpixels.backend=feature_clusters (label-free); the stages that depend on it are redone"
)

SCANS_FOLDER_HINT = (
    "{root} is a labelled-scans folder (superflow.scans: points, labels and poses; no camera pairs, "
    "superpixels or teacher features), the input of linear-probe, finetune and evaluate. Pretraining "
    "reads a training shard folder (superflow.shard) instead: make one in a new folder from a dataset with "
    "cameras (nuScenes or the synthetic world; SemanticKITTI has none), e.g. `superflow-pipeline run "
    "--dataroot <dataset root> --out <new folder>` or `make preprocess`, and pass that folder as --data; "
    "this scans folder needs no change"
)


def resolve_for_data(config: PretrainConfig, summary: DataSummary) -> PretrainConfig:
    """The config with loss.itl / loss.ctl ``"auto"`` resolved against the data (one log line when
    they go off), after refusing, before any step, objectives the data cannot feed.

    Raises:
        ConfigError: an explicit ``loss.itl=true`` / ``loss.ctl=true`` on class-agnostic shards, or
            nothing left to train once the auto terms are off.
    """
    semantic = summary.semantic and summary.superpixels_per_sample is not None
    explicit = [name for name, on in (("loss.itl", config.loss.itl), ("loss.ctl", config.loss.ctl)) if on is True]
    if explicit and not semantic:
        raise ConfigError(
            f"{', '.join(explicit)}=true, but the superpixels of this data are class-agnostic "
            f"(backend {summary.superpixel_backend!r}); " + SEMANTIC_HINT + "; or set "
            + " ".join(f"{name}=auto" for name in explicit)
        )
    try:
        loss, why = config.loss.with_temporal(semantic, config.data.temporal)
    except ConfigError as exc:
        raise ConfigError(
            f"{exc}: loss.itl/loss.ctl=auto are off for this data (backend {summary.superpixel_backend!r}, "
            f"data.temporal={config.data.temporal}); turn loss.spatial or loss.d2s on"
        ) from exc
    if why is not None:
        hint = SEMANTIC_HINT if not semantic else "set data.temporal=true to load t - dt and t + dt"
        logger.warning("%s (superpixel backend %r); training without them. %s",
                       why, summary.superpixel_backend, hint)
    resolved = replace(config, loss=loss)
    check_data(resolved, summary)
    return resolved


def check_data(config: PretrainConfig, summary: DataSummary) -> None:
    """Warn, before any step, about data that makes an objective trivial or a teacher a smoke test."""
    if config.loss.d2s and summary.num_sweeps == 0:
        logger.warning("the shards hold no previous sweep: the dense cloud equals the keyframe, so D2S is trivial")
    if summary.teacher == "demo-random-init":
        logger.warning("teacher is %r: pretraining against random features is a smoke test, not a result",
                       summary.teacher)


def preflight_shards(index: DataIndex) -> None:
    """Fail before the first step on the shard faults the loader would only meet mid-epoch.

    Checks every shard's schema id and version (a labelled-scans folder is named as such: it cannot be
    pretrained on), its features/ group and that it holds samples. Only the group metadata is read
    (about a millisecond a shard); the loader validates the rest when it opens a shard.
    """
    for shard in range(len(index.shards)):
        path = index.shard_path(shard)
        try:
            attrs = zarr.open_group(path, mode="r", zarr_format=3).attrs.asdict()
        except (zarr.errors.GroupNotFoundError, FileNotFoundError) as exc:
            raise SchemaError(f"{path}: not a Zarr v3 group ({exc}); {SHARD.rerun_hint()}") from exc
        if attrs.get(ZARR_ID_ATTR) == SCANS.id:
            raise TrainerError(f"{path}: " + SCANS_FOLDER_HINT.format(root=index.root))
        check_identity(attrs.get(ZARR_ID_ATTR), attrs.get(ZARR_VERSION_ATTR), SHARD, str(path))
        if not (path / "features").is_dir():
            raise TrainerError(f"{path}: the shard has no features/ group (teacher features missing); " + FEATURES_HINT)
        if not attrs.get("sample_tokens"):
            raise TrainerError(
                f"{path}: the shard holds no sample although frames.parquet lists samples in it; "
                "re-run `superflow-pipeline run --stage write --force`"
            )


def build_model(config: PretrainConfig, summary: DataSummary) -> PretrainModel:
    """A freshly initialised backbone + heads for this config and data."""
    return PretrainModel(
        scaled_architecture(config.model.backbone, config.model.width_scale),
        in_channels=NUM_POINT_FEATURES,
        feature_dim=summary.feature_dim,
        embed_dim=config.model.embed_dim,
        voxel=config.model.voxel_spec(),
        use_image=config.loss.uses_image_head,
        use_dense=config.loss.d2s,
        normalize=config.loss.normalize,
        neighbours=config.loss.temporal_neighbours,
    )


def build_optimizer(model: torch.nn.Module, optim: OptimConfig) -> AdamW:
    """AdamW over every trainable parameter (backbone and both heads)."""
    return AdamW(model.parameters(), lr=optim.lr, weight_decay=optim.weight_decay)


def build_scheduler(optimizer: AdamW, optim: OptimConfig, total_steps: int) -> OneCycleLR:
    """OneCycle over ``total_steps``: lr / div_factor up to lr over pct_start, then cosine down.

    Only the learning rate cycles; AdamW's beta1 stays fixed (cycle_momentum=False), since the paper
    names a OneCycle *learning rate* schedule.
    """
    return OneCycleLR(
        optimizer,
        max_lr=optim.lr,
        total_steps=total_steps,
        pct_start=optim.pct_start,
        div_factor=optim.div_factor,
        final_div_factor=optim.final_div_factor,
        cycle_momentum=False,
    )


@dataclass
class Amp:
    """Mixed-precision set-up: autocast dtype (None = off) and the fp16 gradient scaler."""

    dtype: torch.dtype | None
    scaler: torch.amp.GradScaler | None
    device_type: str

    def autocast(self) -> AbstractContextManager[Any]:
        if self.dtype is None:
            return nullcontext()
        return torch.autocast(device_type=self.device_type, dtype=self.dtype)


def amp_setup(mode: str, device: torch.device) -> Amp:
    """``optim.amp`` -> `Amp`. AMP is CUDA-only: on CPU every mode but ``off`` is refused or ignored."""
    if device.type != "cuda":
        if mode in ("bf16", "fp16"):
            raise ConfigError(f"optim.amp={mode} needs a CUDA device (got {device}); use optim.amp=auto or off")
        return Amp(None, None, device.type)
    if mode == "off":
        return Amp(None, None, "cuda")
    if mode == "auto":
        mode = "bf16" if torch.cuda.is_bf16_supported() else "fp16"
    if mode == "bf16":
        return Amp(torch.bfloat16, None, "cuda")
    return Amp(torch.float16, torch.amp.GradScaler("cuda"), "cuda")


@dataclass(frozen=True)
class Position:
    """Where a run stands: optimizer steps done, epoch to continue in, its batches already consumed."""

    step: int = 0
    epoch: int = 0
    step_in_epoch: int = 0


def training_state(
    model: PretrainModel,
    optimizer: AdamW,
    scheduler: OneCycleLR,
    amp: Amp,
    config: PretrainConfig,
    summary: DataSummary,
    position: Position,
    rng: list[dict[str, Any]],
    window: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The checkpoint dict (layout: `superflow.trainer.pretrain.checkpoint`)."""
    arch = model.backbone.config
    return {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "step": position.step,
        "epoch": position.epoch,
        "step_in_epoch": position.step_in_epoch,
        "world_size": len(rng),
        "model": model.backbone.state_dict(),
        "heads": {"point": model.point_head.state_dict(), "image": model.image_head.state_dict()},
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "scaler": amp.scaler.state_dict() if amp.scaler is not None else None,
        "rng": rng,
        "window": window if window is not None else [{"sums": {}, "steps": 0} for _ in rng],
        "config": config_to_dict(config),
        "schema_version": SHARD.version,
        "backbone": config.model.backbone,
        "architecture": {
            "block": arch.block, "layers": list(arch.layers), "planes": list(arch.planes), "init_dim": arch.init_dim
        },
        "in_channels": model.in_channels,
        "out_channels": model.backbone.out_channels,
        "voxel": {"kind": model.voxel.kind, "size": list(model.voxel.size)},
        "data": {
            "teacher": summary.teacher,
            "superpixel_backend": summary.superpixel_backend,
            "feature_dim": summary.feature_dim,
            "num_samples": summary.num_samples,
        },
    }


def restore_training_state(
    state: dict[str, Any], model: PretrainModel, optimizer: AdamW, scheduler: OneCycleLR, amp: Amp
) -> Position:
    """Load a checkpoint dict into the freshly built objects; returns where to continue."""
    try:
        model.backbone.load_state_dict(state["model"])
        model.point_head.load_state_dict(state["heads"]["point"])
        model.image_head.load_state_dict(state["heads"]["image"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
    except (RuntimeError, KeyError, ValueError) as exc:
        raise CheckpointError(f"the checkpoint does not fit this model/optimizer: {exc}; start a new run") from exc
    if amp.scaler is not None and state.get("scaler") is not None:
        amp.scaler.load_state_dict(state["scaler"])
    return Position(int(state["step"]), int(state["epoch"]), int(state["step_in_epoch"]))


def check_resumable(state: dict[str, Any], config: PretrainConfig, world_size: int) -> None:
    """Refuse a resume that would not continue the same computation."""
    if state.get("schema_version") != SHARD.version:
        raise CheckpointError(
            f"the checkpoint was trained on shards of schema version {state.get('schema_version')}, this code reads "
            f"{SHARD.version}; start a new run"
        )
    if state.get("world_size") != world_size:
        raise CheckpointError(
            f"the checkpoint was written by {state.get('world_size')} process(es), this run has {world_size}; the data "
            "split depends on it: resume with the same torchrun --nproc_per_node"
        )
    saved, now = _flat(state["config"]), _flat(config_to_dict(config))
    changed = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k) and k not in RESUMABLE_KEYS)
    if changed:
        detail = ", ".join(f"{k}: {saved.get(k)!r} -> {now.get(k)!r}" for k in changed[:5])
        raise CheckpointError(
            f"cannot resume with a changed config ({detail}); only {sorted(RESUMABLE_KEYS)} may change. "
            "Pass the run's config.yaml again, or start a new run in another folder"
        )


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, f"{name}."))
        else:
            out[name] = value
    return out

