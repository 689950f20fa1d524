"""Configuration of `superflow-train linear-probe` / `finetune`: frozen dataclasses with the paper's defaults.

Three layers (STYLE.md principle 11): the defaults below, one optional YAML file, ``key=value``
overrides (`superflow.schemas.config.resolve_config`); unknown keys and wrong types are errors. The
resolved config is saved as ``<run>/config.yaml`` and inside ``<run>/model.pt``.

Defaults (ANCHORS.md "fine-tuning / linear probing"; paper Sec. 5.1): AdamW, lr 0.01 for the head and
0.001 for the backbone, OneCycle, 100 epochs, batch 2, CE + Lovasz-softmax for fine-tuning (CE alone
for linear probing unless ``loss.lovasz=true``), BatchNorm momentum 0.02 while fine-tuning. Linear
probing keeps the backbone frozen and in eval mode, BatchNorm included, for the whole run.

Keys::

    data.val_scenes        validation scenes by name; () = the last scene (scene names sorted)
    data.fraction          label fraction of the training scans (1%: 0.01; Half: 0.5; 1.0: all)
    data.portion_rule      how the fraction's scans are chosen: auto (nuScenes: scene_nested, any other
                           dataset: stride), stride (SLidR's every-k-th scan, f = 1/k) or scene_nested
                           (`trainer.downstream.selection`)
    data.split_seed        seed of the scene_nested rule's split file (`trainer.eval.splits`)
    data.batch_size        scans per step
    data.augment.*         rotation about z, x/y flips, scaling (`trainer.data.config.AugmentConfig`)
    data.intensity_scale   stored reflectance factor; null = the pretrained backbone's (random: 1/255)
    model.*                the backbone of ``--init random`` (ignored for a pretrained backbone,
                           whose file fixes architecture and voxels): backbone, width_scale, voxel,
                           voxel_size, voxel_phi_deg; model.bn_momentum applies to fine-tuning;
                           model.head_norm: affine-free BatchNorm before the linear head
    optim.*                head_lr, backbone_lr, weight_decay, pct_start, div_factor,
                           final_div_factor, epochs, grad_clip_norm
    loss.*                 lovasz (null = on for fine-tuning, off for linear probing), ce_weight,
                           lovasz_weight
    run.*                  seed, device, max_steps, log_every, progress, cache_features
    semi.*                 `SemiConfig` only (``superflow-train semi``): LaserMix and mean-teacher settings

``run.cache_features`` (linear probing only, augmentation off): the frozen backbone's features are
computed once per training scan and reused every epoch, so only the head runs per step. The result
is the same as without the cache (the frozen, eval-mode backbone is a fixed function of its input).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

from superflow.schemas.errors import ConfigError
from superflow.trainer.data.config import AugmentConfig
from superflow.trainer.eval.portions import PORTION_RULES
from superflow.trainer.settings import BackboneConfig, check_run, check_schedule

Mode = Literal["linear_probe", "finetune"]
MODES: tuple[str, ...] = ("linear_probe", "finetune")
RANDOM_INIT = "random"
DEFAULT_INTENSITY_SCALE = 1.0 / 255.0


@dataclass(frozen=True)
class ScanDataConfig:
    """Which scans train and validate, and how they are fed.

    Attributes:
        val_scenes: scene names held out for validation; empty = the last scene by sorted name (the
            synthetic world: its last scene).
        fraction: label fraction in (0, 1] of the training scans (the portion's list file fixes which).
        portion_rule: ``auto``, ``stride`` or ``scene_nested`` (`trainer.downstream.selection.resolve_rule`).
        split_seed: seed the scene_nested splits file is drawn with.
        batch_size: scans per optimizer step.
        augment: training augmentation (evaluation never augments).
        intensity_scale: factor applied to the stored reflectance; None takes the pretrained
            backbone's (its ``input_features.intensity_scale``), or 1/255 for a random backbone.
    """

    val_scenes: tuple[str, ...] = ()
    fraction: float = 1.0
    portion_rule: str = "auto"
    split_seed: int = 0
    batch_size: int = 2
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    intensity_scale: float | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction <= 1.0:
            raise ConfigError(f"data.fraction must lie in (0, 1] (1% is 0.01), got {self.fraction}")
        if self.portion_rule not in PORTION_RULES:
            raise ConfigError(f"data.portion_rule must be one of {list(PORTION_RULES)}, got {self.portion_rule!r}")
        if self.batch_size < 1:
            raise ConfigError(f"data.batch_size must be >= 1, got {self.batch_size}")
        if self.intensity_scale is not None and not self.intensity_scale > 0:
            raise ConfigError(f"data.intensity_scale must be > 0 or null, got {self.intensity_scale}")


@dataclass(frozen=True)
class SegModelConfig(BackboneConfig):
    """The backbone built for ``--init random`` (`BackboneConfig`), and BatchNorm while fine-tuning.

    Attributes:
        bn_momentum: BatchNorm momentum (torch convention: weight of the new batch) while fine-tuning.
        head_norm: an affine-free BatchNorm before the linear head (`downstream.model` says why).
    """

    bn_momentum: float = 0.02
    head_norm: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.bn_momentum <= 1:
            raise ConfigError(f"model.bn_momentum must lie in (0, 1], got {self.bn_momentum}")


@dataclass(frozen=True)
class SegOptimConfig:
    """AdamW with two learning rates (head, backbone) and one OneCycle schedule over all steps.

    Attributes:
        head_lr: peak learning rate of the linear segmentation head.
        backbone_lr: peak learning rate of the backbone (fine-tuning and semi; a linear probe freezes it).
        weight_decay: AdamW's decoupled weight decay.
        pct_start, div_factor, final_div_factor: OneCycle shape (start lr = peak / div_factor, final
            lr = start lr / final_div_factor).
        epochs: passes over the training scans.
        grad_clip_norm: clip the global gradient norm to this value; None disables clipping.
    """

    head_lr: float = 0.01
    backbone_lr: float = 0.001
    weight_decay: float = 0.01
    pct_start: float = 0.2
    div_factor: float = 25.0
    final_div_factor: float = 100.0
    epochs: int = 100
    grad_clip_norm: float | None = 10.0

    def __post_init__(self) -> None:
        if self.head_lr <= 0 or self.backbone_lr <= 0 or self.weight_decay < 0:
            raise ConfigError("optim.head_lr and optim.backbone_lr must be > 0, optim.weight_decay >= 0")
        check_schedule(self)


@dataclass(frozen=True)
class SegLossConfig:
    """Cross-entropy plus, optionally, Lovasz-softmax (`trainer.eval.lovasz.lovasz_softmax`).

    Attributes:
        lovasz: add the Lovasz term; None = on for fine-tuning, off for linear probing.
        ce_weight, lovasz_weight: the terms' factors.
    """

    lovasz: bool | None = None
    ce_weight: float = 1.0
    lovasz_weight: float = 1.0

    def __post_init__(self) -> None:
        if self.ce_weight < 0 or self.lovasz_weight < 0 or self.ce_weight + self.lovasz_weight == 0:
            raise ConfigError("loss weights must be >= 0 and not both 0")

    def uses_lovasz(self, mode: str) -> bool:
        """Whether the Lovasz term is on in ``mode``."""
        return mode == "finetune" if self.lovasz is None else self.lovasz


@dataclass(frozen=True)
class SegRunConfig:
    """Seeding, device, logging, where to stop, and the linear-probing feature cache.

    Attributes:
        seed: seeds python, numpy and torch, and the order scans are drawn in.
        device: ``"auto"`` (CUDA if present), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.
        max_steps: stop after this many optimizer steps (smoke runs); None trains every epoch.
        log_every: append a row to metrics.csv every this many steps.
        progress: show progress (a bar on a terminal, a log line otherwise).
        cache_features: linear-probe only: run the frozen backbone once per scan and train the head
            on the cached features (needs augmentation off).
    """

    seed: int = 0
    device: str = "auto"
    max_steps: int | None = None
    log_every: int = 10
    progress: bool = True
    cache_features: bool = False

    def __post_init__(self) -> None:
        if self.log_every < 1:
            raise ConfigError(f"run.log_every must be >= 1, got {self.log_every}")
        check_run(self)


@dataclass(frozen=True)
class DownstreamConfig:
    """Everything `train_downstream` needs besides the data folder, run folder, mode and init."""

    data: ScanDataConfig = field(default_factory=ScanDataConfig)
    model: SegModelConfig = field(default_factory=SegModelConfig)
    optim: SegOptimConfig = field(default_factory=SegOptimConfig)
    loss: SegLossConfig = field(default_factory=SegLossConfig)
    run: SegRunConfig = field(default_factory=SegRunConfig)


def check_mode(config: DownstreamConfig, mode: str) -> None:
    """Refuse combinations the mode cannot run."""
    if mode not in MODES:
        raise ConfigError(f"unknown downstream mode {mode!r}; known: {list(MODES)}")
    if config.run.cache_features:
        if mode != "linear_probe":
            raise ConfigError("run.cache_features needs a frozen backbone: it is for linear-probe only")
        if config.data.augment.enabled:
            raise ConfigError(
                "run.cache_features reuses one forward per scan, which augmentation would change every epoch: "
                "switch augmentation off (data.augment.rotate_z=false data.augment.flip_x=false "
                "data.augment.flip_y=false data.augment.scale=false) or set run.cache_features=false"
            )


# --- LaserMix semi-supervised fine-tuning (`superflow-train semi`, `trainer.semi`) -----------------------

class SemiDefaults(NamedTuple):
    """The per-dataset LaserMix settings (`SemiSlice.resolved`).

    Attributes:
        pitch_deg: (down, up) pitch range of the mix, degrees.
        pseudo_threshold: teacher confidence a pseudo label needs.
        mt_weight: weight of the mean-teacher MSE.
        lovasz_weight: weight of the Lovasz term in the supervised and the mix loss (0 = CE only).
    """

    pitch_deg: tuple[float, float]
    pseudo_threshold: float
    mt_weight: float
    lovasz_weight: float


# Per-dataset LaserMix defaults (ROBUSTNESS.md section 2, configs/lasermix/). The MSE and Lovasz weights are
# their MinkUNet-18 config's for SemanticKITTI (CE only: no Lovasz term) and their Cylinder3D config's (the
# only nuScenes one) for nuScenes (CE weight 1, Lovasz weight 2).
SEMI_DATASET_DEFAULTS: dict[str, SemiDefaults] = {
    "nuscenes": SemiDefaults((-30.0, 10.0), 0.95, 500.0, 2.0),
    "semantickitti": SemiDefaults((-25.0, 3.0), 0.9, 200.0, 0.0),
}


@dataclass(frozen=True)
class SemiSlice:
    """LaserMix mixing, pseudo labels, mean teacher and loss weights; None = the dataset's default.

    Attributes:
        num_areas: the number of pitch areas is drawn uniformly from these each step.
        pitch_deg: (down, up) pitch range in degrees; None = by dataset (`SEMI_DATASET_DEFAULTS`).
        pseudo_threshold: teacher softmax confidence below which a pseudo label is ignored; None = by dataset.
        mt_weight: weight of the mean-teacher MSE (mean over points and classes); None = by dataset.
        lovasz_weight: weight of the Lovasz term of the supervised and the mix loss (their CE weight is
            ``loss.ce_weight``); 0 = CE only (the term is not computed); None = by dataset. It replaces
            ``loss.lovasz`` / ``loss.lovasz_weight``, which semi refuses to take.
        sup_weight, unsup_weight: weights of the supervised and the mix loss.
        ema_momentum: teacher = (1 - m) teacher + m student, every step, parameters only.
        checkpoint_every: steps between resumable checkpoints (``<run>/checkpoints/``).
        keep_last: checkpoints kept.
    """

    num_areas: tuple[int, ...] = (3, 4, 5, 6)
    pitch_deg: tuple[float, float] | None = None
    pseudo_threshold: float | None = None
    mt_weight: float | None = None
    lovasz_weight: float | None = None
    sup_weight: float = 1.0
    unsup_weight: float = 1.0
    ema_momentum: float = 0.01
    checkpoint_every: int = 200
    keep_last: int = 2

    def __post_init__(self) -> None:
        if not self.num_areas or any(a < 1 for a in self.num_areas):
            raise ConfigError(f"semi.num_areas must be a non-empty list of ints >= 1, got {list(self.num_areas)}")
        if self.pitch_deg is not None and not (len(self.pitch_deg) == 2 and self.pitch_deg[0] < self.pitch_deg[1]):
            raise ConfigError(f"semi.pitch_deg must be [down, up] degrees with down < up, got {self.pitch_deg}")
        if self.pseudo_threshold is not None and not 0.0 <= self.pseudo_threshold <= 1.0:
            raise ConfigError(f"semi.pseudo_threshold must lie in [0, 1], got {self.pseudo_threshold}")
        if min(self.sup_weight, self.unsup_weight, self.mt_weight or 0.0, self.lovasz_weight or 0.0) < 0:
            raise ConfigError("semi.sup_weight, semi.unsup_weight, semi.mt_weight and semi.lovasz_weight must be >= 0")
        if not 0.0 < self.ema_momentum <= 1.0:
            raise ConfigError(f"semi.ema_momentum must lie in (0, 1], got {self.ema_momentum}")
        if self.checkpoint_every < 1 or self.keep_last < 1:
            raise ConfigError("semi.checkpoint_every and semi.keep_last must be >= 1")

    def resolved(self, dataset: str) -> SemiDefaults:
        """The per-dataset settings, the unset (None) ones from the dataset's LaserMix defaults.

        Args:
            dataset: the data folder's dataset name (frames.parquet ``dataset``, e.g. ``nuscenes/v1.0-mini``).
        """
        own = (self.pitch_deg, self.pseudo_threshold, self.mt_weight, self.lovasz_weight)
        if all(value is not None for value in own):
            return SemiDefaults(*own)  # type: ignore[arg-type]  # none is None here
        family = dataset.split("/")[0].lower()
        if family not in SEMI_DATASET_DEFAULTS:
            raise ConfigError(
                f"dataset {dataset!r} has no LaserMix defaults (known: {sorted(SEMI_DATASET_DEFAULTS)}); set "
                "semi.pitch_deg=[down,up] semi.pseudo_threshold=... semi.mt_weight=... semi.lovasz_weight=... explicitly"
            )
        defaults = SEMI_DATASET_DEFAULTS[family]
        return SemiDefaults(*(default if value is None else value for value, default in zip(own, defaults)))


@dataclass(frozen=True)
class SemiConfig(DownstreamConfig):
    """`superflow-train semi`: the fine-tuning config (backbone, optimiser, CE + Lovasz) plus ``semi.*``."""

    semi: SemiSlice = field(default_factory=SemiSlice)
