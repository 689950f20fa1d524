"""Configuration of the streaming data loader: frozen dataclasses, checked when built.

They plug into `superflow.schemas.config` (YAML file + `data.batch_size=8` style overrides), so a wrong
value is a `ConfigError` raised when the config is resolved, not a crash in a worker process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from superflow.schemas.errors import ConfigError


@dataclass(frozen=True)
class AugmentConfig:
    """Per-frame augmentation of a LiDAR frame (one transform shared by its sparse and dense cloud).

    The transform is linear (no translation, no point dropped or reordered), so every point keeps its
    superpoint id: flip x and/or y (each with probability `flip_p`), then rotate about z by an angle
    uniform in [-pi, pi], then scale uniformly by a factor drawn from `scale_range`.

    Attributes:
        rotate_z: rotate about the vertical axis by an angle uniform in [-pi, pi].
        flip_x, flip_y: mirror the x (y) coordinate, each with probability `flip_p`.
        flip_p: the probability of each flip.
        scale: scale the frame by one factor drawn uniformly from `scale_range`.
        scale_range: [low, high] of the scale factor.
    """

    rotate_z: bool = True
    flip_x: bool = True
    flip_y: bool = True
    flip_p: float = 0.5
    scale: bool = True
    scale_range: tuple[float, float] = (0.95, 1.05)

    def __post_init__(self) -> None:
        if not 0.0 <= self.flip_p <= 1.0:
            raise ConfigError(f"data.augment.flip_p must lie in [0, 1], got {self.flip_p}")
        if len(self.scale_range) != 2:
            raise ConfigError(
                f"data.augment.scale_range needs two values [low, high], got {self.scale_range}"
            )
        low, high = self.scale_range
        if not (0.0 < low <= high and math.isfinite(high)):
            raise ConfigError(
                f"data.augment.scale_range must satisfy 0 < low <= high, got {self.scale_range}"
            )

    @property
    def enabled(self) -> bool:
        """Whether any augmentation is switched on."""
        return self.rotate_z or self.flip_x or self.flip_y or self.scale

    @classmethod
    def off(cls) -> AugmentConfig:
        """No augmentation at all (evaluation, tests)."""
        return cls(rotate_z=False, flip_x=False, flip_y=False, scale=False)


@dataclass(frozen=True)
class DataConfig:
    """How the trainer streams shards.

    Attributes:
        batch_size: samples per batch on each rank.
        num_workers: DataLoader worker processes per rank (0 = load in the main process).
        shuffle_buffer: samples a worker mixes before yielding (<= 1: stream order, no mixing).
        temporal: also load the frames at t - dt and t + dt (`TripletBatch.prev` / `.next`).
        dense: also load the dense cloud (keyframe + sweeps) of every frame.
        max_dense_sweeps: keep the keyframe's points and only the K nearest previous sweeps of the
            dense cloud (K counts previous sweeps, like the shard attribute `num_sweeps`; 0 keeps the
            keyframe points only); None keeps every sweep the shards hold.
        augment: the per-frame augmentation.
        intensity_scale: factor applied to the stored reflectance (nuScenes 0..255 -> ~[0, 1]).
        drop_last: drop samples so every batch is full (otherwise each rank ends with at most one
            partial batch); either way the ranks get the same number of batches.
    """

    batch_size: int = 4
    num_workers: int = 2
    shuffle_buffer: int = 64
    temporal: bool = True
    dense: bool = True
    max_dense_sweeps: int | None = None
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    intensity_scale: float = 1.0 / 255.0
    drop_last: bool = True

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ConfigError(f"data.batch_size must be >= 1, got {self.batch_size}")
        if self.num_workers < 0:
            raise ConfigError(f"data.num_workers must be >= 0, got {self.num_workers}")
        if self.shuffle_buffer < 0:
            raise ConfigError(f"data.shuffle_buffer must be >= 0, got {self.shuffle_buffer}")
        if self.max_dense_sweeps is not None and self.max_dense_sweeps < 0:
            raise ConfigError(f"data.max_dense_sweeps must be >= 0 or null, got {self.max_dense_sweeps}")
        if not (math.isfinite(self.intensity_scale) and self.intensity_scale > 0.0):
            raise ConfigError(f"data.intensity_scale must be a positive number, got {self.intensity_scale}")
