"""Configuration of `superflow-train pretrain`: frozen dataclasses with the paper's defaults.

Three layers (STYLE.md principle 11): the defaults below, one optional YAML file, then ``key=value``
overrides, resolved by `superflow.schemas.config.resolve_config` (unknown keys and wrong types are
errors). The resolved config is saved as ``<run>/config.yaml`` and inside every checkpoint.

Defaults (ANCHORS.md; paper Sec. 5.1): MinkUNet-34 on cubic 0.1 m voxels, 64-d embeddings,
temperature 0.07, every objective on with weight 1, AdamW lr 0.01 / weight decay 0.01, OneCycle
(pct_start 0.2, div 25, final div 100), 50 epochs, batch 4 per process.

The SLidR-like baseline is ``loss.d2s=false loss.itl=false loss.ctl=false data.temporal=false
data.dense=false`` (spatial contrast on the keyframe only).

Example::

    cfg = resolve_config(PretrainConfig, "pretrain.yaml", ["optim.epochs=10", "loss.negatives=sample"])
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from superflow.schemas.errors import ConfigError
from superflow.trainer.data.config import DataConfig
from superflow.trainer.models import BACKBONES
from superflow.trainer.sparse.voxelize import VoxelSpec

Negatives = Literal["batch", "sample", "gathered"]
Switch = bool | Literal["auto"]
Normalize = Literal["point_mean", "point_mean_renorm", "mean_renorm"]
Neighbours = Literal["both", "prev", "next"]
AmpMode = Literal["auto", "off", "bf16", "fp16"]

# Keys that only change how a run is observed or where it stops, never what it computes: a resumed
# run may differ from its checkpoint in these and nothing else.
RESUMABLE_KEYS = frozenset(
    {
        "run.max_steps",
        "run.log_every",
        "run.checkpoint_every",
        "run.keep_last",
        "run.progress",
        "run.record_samples",
        "run.device",
    }
)


@dataclass(frozen=True)
class BackboneConfig:
    """The 3D backbone and its voxel grid: the ``model.*`` keys pretraining and the downstream commands share.

    Attributes:
        backbone: a key of `superflow.trainer.models.BACKBONES` (minkunet18/34/50/101).
        voxel: ``"cubic"`` or ``"cylindrical"`` cells.
        voxel_size: cubic cell edge in metres; for cylindrical cells the radius and height step.
        voxel_phi_deg: azimuth step of cylindrical cells in degrees (unused for cubic cells).
        width_scale: multiplies every stage width of the backbone; 1.0 is the published network,
            smaller values give tiny networks for smoke runs and tests.
    """

    backbone: str = "minkunet34"
    voxel: Literal["cubic", "cylindrical"] = "cubic"
    voxel_size: float = 0.1
    voxel_phi_deg: float = 1.0
    width_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ConfigError(f"model.backbone {self.backbone!r} is unknown; known: {sorted(BACKBONES)}")
        if self.voxel_size <= 0 or self.voxel_phi_deg <= 0:
            raise ConfigError("model.voxel_size and model.voxel_phi_deg must be > 0")
        if not 0 < self.width_scale <= 4:
            raise ConfigError(f"model.width_scale must lie in (0, 4], got {self.width_scale}")

    def voxel_spec(self) -> VoxelSpec:
        """The voxel grid of this config."""
        if self.voxel == "cylindrical":
            return VoxelSpec.cylindrical(self.voxel_size, self.voxel_phi_deg, self.voxel_size)
        return VoxelSpec.cubic(self.voxel_size)


@dataclass(frozen=True)
class ModelConfig(BackboneConfig):
    """The backbone and voxel grid (`BackboneConfig`) plus the width of the embedding space.

    Attributes:
        embed_dim: C, the width of the shared 2D/3D embedding space.
    """

    embed_dim: int = 64

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.embed_dim < 1:
            raise ConfigError(f"model.embed_dim must be >= 1, got {self.embed_dim}")


@dataclass(frozen=True)
class LossConfig:
    """Which objectives run, their weights, and where the negatives come from.

    Attributes:
        temperature: tau of every contrastive term (Eq. 2, 5, 6, 7).
        spatial, d2s, itl, ctl: switch the spatial (Eq. 5), dense-to-sparse (Eq. 4), intra-sensor
            temporal (Eq. 6) and cross-sensor temporal (Eq. 7) objectives on or off. ``itl`` and
            ``ctl`` default to ``"auto"``: on when the shards hold semantic superpixels (class ids
            shared over views and time, which Eq. 6 and 7 pool by) and data.temporal is on, off
            otherwise, with one log line saying why (`with_temporal`). An explicit ``true`` on
            class-agnostic shards is an error.
        spatial_weight, d2s_weight, itl_weight, ctl_weight: the term's factor in the total loss.
        negatives: ``"batch"`` every valid row of the local batch (the peers' choice); ``"sample"``
            only rows of the anchor's own sample; ``"gathered"`` the keys of every DDP rank.
        normalize: where the point embeddings are L2-normalised around the per-superpoint mean
            (docs/LOSSES.md, section 2). ``"point_mean"`` (SLidR's and the official SuperFlow's
            order, the paper's baseline): every point's embedding is normalised and the superpoint
            takes their mean, not normalised again (its norm, < 1, scales the row's contrastive
            logits); ``"point_mean_renorm"``: the same, then the mean is normalised (cosine logits);
            ``"mean_renorm"``: raw point embeddings are averaged, then the mean is normalised. The
            superpixel side is unit rows in every mode, and the dense-to-sparse term (Eq. 4) always
            compares directions (a cosine). The former names ``point`` (= ``point_mean_renorm``,
            not SLidR's order although documented so) and ``pooled`` (= ``mean_renorm``) are refused.
        temporal_neighbours: the frames beside t that the objectives use (with data.temporal on):
            ``"both"`` t - dt and t + dt (the paper's three frames), ``"prev"`` t - dt only or
            ``"next"`` t + dt only (the paper's two-frame ablation row). The spatial term averages over
            t and the neighbours used, ITL / CTL over the directions used; the unused neighbour never
            enters the backbone (`objectives.used_frames`, `model.PretrainModel`).
    """

    temperature: float = 0.07
    spatial: bool = True
    d2s: bool = True
    itl: Switch = "auto"
    ctl: Switch = "auto"
    spatial_weight: float = 1.0
    d2s_weight: float = 1.0
    itl_weight: float = 1.0
    ctl_weight: float = 1.0
    negatives: Negatives = "batch"
    normalize: Normalize = "point_mean"
    temporal_neighbours: Neighbours = "both"

    def __post_init__(self) -> None:
        if self.temperature <= 0:
            raise ConfigError(f"loss.temperature must be > 0, got {self.temperature}")
        if not (self.spatial or self.d2s or self.itl is not False or self.ctl is not False):
            raise ConfigError("every objective is off; turn at least one of loss.spatial/d2s/itl/ctl on")
        weights = (self.spatial_weight, self.d2s_weight, self.itl_weight, self.ctl_weight)
        if min(weights) < 0:
            raise ConfigError(f"loss weights must be >= 0, got {weights}")

    @property
    def uses_image_head(self) -> bool:
        """Whether any term reads the 2D embeddings (otherwise the 2D head gets no gradient).

        Raises:
            ConfigError: while ``loss.ctl`` is still ``"auto"`` (resolve it with `with_temporal`).
        """
        if self.ctl == "auto":
            raise ConfigError("loss.ctl is still 'auto'; resolve it against the data (LossConfig.with_temporal) first")
        return self.spatial or self.ctl

    def with_temporal(self, semantic: bool, temporal: bool) -> tuple[LossConfig, str | None]:
        """This config with ``"auto"`` in loss.itl / loss.ctl resolved against the data.

        Args:
            semantic: whether the shards' superpixels carry class ids shared over views and time.
            temporal: whether data.temporal is on (frames at t - dt and t + dt are loaded).

        Returns:
            (the config with plain bools, the reason the auto terms were turned off or None).
        """
        auto = [name for name in ("itl", "ctl") if getattr(self, name) == "auto"]
        if not auto:
            return self, None
        on = semantic and temporal
        resolved = replace(self, **{name: on for name in auto})
        if on:
            return resolved, None
        why = "the shards' superpixels are class-agnostic" if not semantic else "data.temporal is off"
        return resolved, f"{' and '.join(f'loss.{name}' for name in auto)} (auto) off: {why}"


def check_schedule(optim: Any) -> None:
    """Validate the OneCycle and clipping fields every optimiser config shares (pretrain, downstream).

    Raises:
        ConfigError: naming the bad `optim.*` key.
    """
    if not 0 < optim.pct_start < 1:
        raise ConfigError(f"optim.pct_start must lie in (0, 1), got {optim.pct_start}")
    if optim.div_factor <= 0 or optim.final_div_factor <= 0:
        raise ConfigError("optim.div_factor and optim.final_div_factor must be > 0")
    if optim.epochs < 1:
        raise ConfigError(f"optim.epochs must be >= 1, got {optim.epochs}")
    if optim.grad_clip_norm is not None and optim.grad_clip_norm <= 0:
        raise ConfigError(f"optim.grad_clip_norm must be > 0 or null, got {optim.grad_clip_norm}")


def check_run(run: Any) -> None:
    """Validate the `run.max_steps` and `run.device` fields every run config shares (pretrain, downstream).

    Raises:
        ConfigError: naming the bad `run.*` key.
    """
    if run.max_steps is not None and run.max_steps < 1:
        raise ConfigError(f"run.max_steps must be >= 1 or null, got {run.max_steps}")
    if run.device != "auto" and run.device != "cpu" and not run.device.startswith("cuda"):
        raise ConfigError(f"run.device must be auto, cpu, cuda or cuda:N; got {run.device!r}")


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with a OneCycle learning-rate schedule over ``epochs * len(loader)`` steps.

    Attributes:
        lr: peak learning rate of the cycle.
        weight_decay: AdamW's decoupled weight decay.
        pct_start, div_factor, final_div_factor: OneCycle shape (start lr = lr / div_factor, final
            lr = start lr / final_div_factor).
        epochs: passes over the (per-process) data.
        grad_clip_norm: clip the global gradient norm to this value; None disables clipping.
        amp: mixed precision. ``"auto"`` uses bf16 on CUDA devices that support it and is off on
            CPU; ``"fp16"`` adds a gradient scaler; AMP is never used on CPU.
    """

    lr: float = 0.01
    weight_decay: float = 0.01
    pct_start: float = 0.2
    div_factor: float = 25.0
    final_div_factor: float = 100.0
    epochs: int = 50
    grad_clip_norm: float | None = 10.0
    amp: AmpMode = "auto"

    def __post_init__(self) -> None:
        if self.lr <= 0 or self.weight_decay < 0:
            raise ConfigError(f"optim.lr must be > 0 and optim.weight_decay >= 0; got {self.lr}, {self.weight_decay}")
        check_schedule(self)


@dataclass(frozen=True)
class RunConfig:
    """Seeding, checkpointing, logging and where to stop.

    Attributes:
        seed: seeds python, numpy and torch; the loader is seeded by (seed, epoch).
        checkpoint_every: write a checkpoint every this many optimizer steps (and at the end).
        keep_last: checkpoints kept on disk; older ones are deleted.
        log_every: append a row to metrics.csv every this many steps.
        max_steps: stop after this many steps in total (smoke runs); the schedule still spans
            ``optim.epochs``, so a stopped run can be resumed to the end.
        device: ``"auto"`` (CUDA if present, the local rank's GPU under torchrun), ``"cpu"``,
            ``"cuda"`` or ``"cuda:N"``.
        progress: show progress (a bar on a terminal, a log line every 30 s otherwise).
        record_samples: write the sample tokens each rank trained on to ``samples/rank-R.txt``
            (to check how DDP split the data).
    """

    seed: int = 0
    checkpoint_every: int = 1000
    keep_last: int = 3
    log_every: int = 10
    max_steps: int | None = None
    device: str = "auto"
    progress: bool = True
    record_samples: bool = False

    def __post_init__(self) -> None:
        if self.checkpoint_every < 1 or self.keep_last < 1 or self.log_every < 1:
            raise ConfigError("run.checkpoint_every, run.keep_last and run.log_every must be >= 1")
        check_run(self)


@dataclass(frozen=True)
class PretrainConfig:
    """Everything `superflow.trainer.pretrain.loop.pretrain` needs besides the data and run folders."""

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self) -> None:
        if self.loss.d2s and not self.data.dense:
            raise ConfigError("loss.d2s needs the dense cloud: set data.dense=true, or loss.d2s=false")
        # Only an explicit true needs the frames: "auto" turns itself off without them.
        temporal = [name for name, on in (("loss.itl", self.loss.itl), ("loss.ctl", self.loss.ctl)) if on is True]
        if self.loss.temporal_neighbours != "both" and not self.data.temporal:
            raise ConfigError(f"loss.temporal_neighbours={self.loss.temporal_neighbours} picks a frame beside t: "
                              "set data.temporal=true, or loss.temporal_neighbours=both")
        if temporal and not self.data.temporal:
            raise ConfigError(
                f"{' and '.join(temporal)} need the frames at t - dt and t + dt: set data.temporal=true, "
                f"or {' '.join(f'{name}=false' for name in temporal)}"
            )
