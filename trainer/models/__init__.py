"""3D backbones, chosen by name from one plain dict (`BACKBONES`).

Depths follow MinkowskiEngine's ``examples/minkunet.py``: BasicBlock for 18/34, Bottleneck for 50/101,
with 50 and 101 taking 34's stage counts except the deepest encoder stage (6 -> 23 for 101).
"""

from __future__ import annotations

from typing import Protocol

from torch import Tensor

from superflow.schemas.errors import ConfigError
from superflow.trainer.models.minkunet import MinkUNet, MinkUNetConfig
from superflow.trainer.sparse.tensor import SparseTensor


class Backbone(Protocol):
    """What the trainer needs of a 3D backbone."""

    out_channels: int

    def __call__(self, x: SparseTensor) -> SparseTensor: ...

    def point_features(self, x: SparseTensor, inverse: Tensor) -> Tensor: ...


BACKBONES: dict[str, MinkUNetConfig] = {
    "minkunet18": MinkUNetConfig("basic", (2, 2, 2, 2, 2, 2, 2, 2)),
    "minkunet34": MinkUNetConfig("basic", (2, 3, 4, 6, 2, 2, 2, 2)),
    "minkunet50": MinkUNetConfig("bottleneck", (2, 3, 4, 6, 2, 2, 2, 2)),
    "minkunet101": MinkUNetConfig("bottleneck", (2, 3, 4, 23, 2, 2, 2, 2)),
}


def build_backbone(name: str, in_channels: int, out_channels: int | None = None) -> MinkUNet:
    """A freshly initialised backbone.

    Args:
        name: a key of `BACKBONES` (e.g. ``"minkunet34"``).
        in_channels: width of the input voxel features.
        out_channels: width of a final 1x1x1 conv; None keeps the decoder's features (96-d for
            MinkUNet-18/34, 384-d for 50/101).
    """
    config = BACKBONES.get(name)
    if config is None:
        raise ConfigError(f"unknown backbone {name!r}; known: {sorted(BACKBONES)}")
    return MinkUNet(config, in_channels, out_channels)


__all__ = ["BACKBONES", "Backbone", "build_backbone"]
