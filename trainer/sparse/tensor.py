"""The `SparseTensor` structure and the offsets <-> batch-index helpers (convention: package docstring)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

from superflow.trainer.errors import TrainerError


class KernelMapCache:
    """Kernel maps computed once per coordinate set and shared by every tensor on those coordinates.

    A MinkUNet runs a dozen convolutions on the same coordinates; building the neighbour lookup is the
    expensive part, so tensors derived from one another (conv, BatchNorm, ReLU, concatenation) hand
    the same cache object along. Keys are small tuples such as ``("sub", 3)``; values are whatever the
    map builder stored (integer index tensors, never part of the autograd graph).
    """

    def __init__(self) -> None:
        self._maps: dict[tuple[Any, ...], Any] = {}

    def get(self, key: tuple[Any, ...]) -> Any | None:
        """The value stored under ``key``, or None."""
        return self._maps.get(key)

    def put(self, key: tuple[Any, ...], value: Any) -> Any:
        """Store ``value`` under ``key`` and return it."""
        self._maps[key] = value
        return value

    def __len__(self) -> int:
        return len(self._maps)


@dataclass(frozen=True, eq=False)
class SparseTensor:
    """Active voxels of a batch of 3D grids.

    Attributes:
        features: (N, C) floating point, one row per active voxel.
        coords: (N, 4) int64 ``(batch, x, y, z)`` in units of this tensor's grid; int32 input is
            widened to int64. Rows must be unique (voxelisation guarantees it).
        stride: the grid spacing in units of the finest grid (1, 2, 4, ...).
        cache: kernel maps of these coordinates, shared with tensors on the same coordinates.

    Equality is identity (``eq=False``): comparing tensors element-wise has no single truth value.
    """

    features: Tensor
    coords: Tensor
    stride: int = 1
    cache: KernelMapCache = field(default_factory=KernelMapCache, repr=False)

    def __post_init__(self) -> None:
        if self.features.dim() != 2 or not self.features.is_floating_point():
            raise TrainerError(
                f"SparseTensor features must be a 2-D float tensor (N, C); got shape "
                f"{tuple(self.features.shape)} dtype {self.features.dtype}"
            )
        coords = self.coords
        if coords.dim() != 2 or coords.shape[1] != 4 or coords.dtype not in (torch.int32, torch.int64):
            raise TrainerError(
                f"SparseTensor coords must be (N, 4) int32/int64 (batch, x, y, z); got shape "
                f"{tuple(coords.shape)} dtype {coords.dtype}"
            )
        if coords.shape[0] != self.features.shape[0]:
            raise TrainerError(
                f"SparseTensor has {coords.shape[0]} coordinate rows but {self.features.shape[0]} "
                "feature rows; they must match one to one"
            )
        if coords.device != self.features.device:
            raise TrainerError(f"coords on {coords.device} but features on {self.features.device}")
        if self.stride < 1:
            raise TrainerError(f"SparseTensor stride must be >= 1, got {self.stride}")
        if coords.dtype != torch.int64:
            # Frozen dataclass: widening in __post_init__ is the one sanctioned mutation.
            object.__setattr__(self, "coords", coords.long())

    @property
    def num_voxels(self) -> int:
        """Number of active voxels N."""
        return int(self.features.shape[0])

    @property
    def num_channels(self) -> int:
        """Feature width C."""
        return int(self.features.shape[1])

    def replace_features(self, features: Tensor) -> SparseTensor:
        """Same coordinates, stride and kernel-map cache with new (N, C') features."""
        return dataclasses.replace(self, features=features)

    def batch_size(self) -> int:
        """1 + the largest batch index (0 for an empty tensor)."""
        if self.num_voxels == 0:
            return 0
        return int(self.coords[:, 0].max().item()) + 1


def batch_index_from_offsets(offsets: Tensor) -> Tensor:
    """Per-row sample index from ``(B + 1,)`` int64 offsets.

    Args:
        offsets: (B + 1,) int64, non-decreasing, ``offsets[0] == 0``.
    Returns:
        (offsets[-1],) int64 with value ``b`` on rows ``offsets[b]:offsets[b + 1]``.
    """
    check_offsets(offsets)
    counts = offsets[1:] - offsets[:-1]
    return torch.repeat_interleave(torch.arange(counts.numel(), device=offsets.device), counts)


def offsets_from_batch_index(batch_index: Tensor, batch_size: int | None = None) -> Tensor:
    """``(B + 1,)`` int64 offsets from a *sorted* (N,) per-row sample index.

    Args:
        batch_index: (N,) integer, non-decreasing.
        batch_size: B; defaults to ``batch_index.max() + 1`` (so trailing empty samples need it).
    """
    if batch_index.numel() > 1 and bool((batch_index[1:] < batch_index[:-1]).any()):
        raise TrainerError("offsets need rows sorted by sample; sort by batch index first")
    size = batch_size if batch_size is not None else (int(batch_index.max()) + 1 if batch_index.numel() else 0)
    counts = torch.bincount(batch_index.long(), minlength=size)
    if counts.numel() > size:
        raise TrainerError(f"batch index {counts.numel() - 1} is outside batch_size={size}")
    return torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])


def check_offsets(offsets: Tensor, num_rows: int | None = None) -> None:
    """Raise TrainerError unless ``offsets`` is a valid (B + 1,) int64 offsets vector."""
    if offsets.dim() != 1 or offsets.numel() < 1 or offsets.dtype != torch.int64:
        raise TrainerError(
            f"offsets must be a (B + 1,) int64 vector starting at 0; got shape {tuple(offsets.shape)} "
            f"dtype {offsets.dtype}"
        )
    if int(offsets[0]) != 0 or bool((offsets[1:] < offsets[:-1]).any()):
        raise TrainerError(f"offsets must start at 0 and never decrease; got {offsets.tolist()[:8]}...")
    if num_rows is not None and int(offsets[-1]) != num_rows:
        raise TrainerError(f"offsets end at {int(offsets[-1])} but there are {num_rows} rows")
