"""MinkUNet: the sparse U-Net of MinkowskiEngine's examples, on `superflow.trainer.sparse`.

Layout (tensor stride in brackets): stem 5x5x5 conv [1] -> 4 x (kernel-2 stride-2 conv + blocks)
[2, 4, 8, 16] -> 4 x (kernel-2 stride-2 transposed conv, concatenation with the encoder tensor of the
same stride, blocks) [8, 4, 2, 1] -> optional 1x1x1 conv. Every conv but the last is followed by
BatchNorm and ReLU.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.models.blocks import BLOCKS, make_layer
from superflow.trainer.sparse.functional import sparse_cat
from superflow.trainer.sparse.nn import DownsampleConv3d, SparseBatchNorm, SparseReLU, SubmanifoldConv3d, UpsampleConv3d
from superflow.trainer.sparse.tensor import SparseTensor


@dataclass(frozen=True)
class MinkUNetConfig:
    """Depth and width of a MinkUNet.

    Attributes:
        block: ``"basic"`` or ``"bottleneck"`` (x4 expansion).
        layers: blocks per stage, 4 encoder then 4 decoder stages.
        planes: block width per stage (before the bottleneck expansion).
        init_dim: width of the 5x5x5 stem.
    """

    block: str
    layers: tuple[int, ...]
    planes: tuple[int, ...] = (32, 64, 128, 256, 256, 128, 96, 96)
    init_dim: int = 32

    def __post_init__(self) -> None:
        if self.block not in BLOCKS:
            raise ConfigError(f"unknown block {self.block!r}; known: {sorted(BLOCKS)}")
        if len(self.layers) != 8 or len(self.planes) != 8 or min(self.layers) < 1:
            raise ConfigError(f"a MinkUNet needs 8 stages of >= 1 block; got layers={self.layers} planes={self.planes}")


def _conv_bn_relu(conv: nn.Module, channels: int) -> nn.ModuleDict:
    return nn.ModuleDict({"conv": conv, "bn": SparseBatchNorm(channels), "relu": SparseReLU()})


class MinkUNet(nn.Module):
    """Sparse U-Net producing per-voxel features.

    Args:
        config: depth and width.
        in_channels: width of the input voxel features.
        out_channels: width of a final 1x1x1 conv (with bias); None returns the last decoder
            features directly (``planes[7] * expansion`` wide: 96 for MinkUNet-18/34).
    """

    def __init__(self, config: MinkUNetConfig, in_channels: int, out_channels: int | None = None) -> None:
        super().__init__()
        block = BLOCKS[config.block]
        exp, planes, layers = block.expansion, config.planes, config.layers
        self.config = config
        self.stem = _conv_bn_relu(SubmanifoldConv3d(in_channels, config.init_dim, 5), config.init_dim)
        self.down = nn.ModuleList()
        self.encoder = nn.ModuleList()
        width = config.init_dim
        skip_widths = [width]
        for stage in range(4):
            self.down.append(_conv_bn_relu(DownsampleConv3d(width, width), width))
            self.encoder.append(make_layer(block, width, planes[stage], layers[stage]))
            width = planes[stage] * exp
            skip_widths.append(width)
        self.up = nn.ModuleList()
        self.decoder = nn.ModuleList()
        for stage in range(4, 8):
            self.up.append(_conv_bn_relu(UpsampleConv3d(width, planes[stage]), planes[stage]))
            skip = skip_widths[7 - stage]  # stride 8, 4, 2, 1 encoder outputs
            self.decoder.append(make_layer(block, planes[stage] + skip, planes[stage], layers[stage]))
            width = planes[stage] * exp
        self.final = SubmanifoldConv3d(width, out_channels, 1, bias=True) if out_channels is not None else None
        self.out_channels = out_channels if out_channels is not None else width

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, in_channels) voxels at stride 1 -> (N, out_channels) on the same rows and coordinates."""
        if x.stride != 1:
            raise TrainerError(f"MinkUNet expects a stride-1 input tensor, got stride {x.stride}")
        out = _run(self.stem, x)
        skips = [out]
        for down, layer in zip(self.down, self.encoder):
            out = layer(_run(down, out))
            skips.append(out)
        skips.pop()  # the stride-16 output is the bottom of the U, not a skip
        for up, layer in zip(self.up, self.decoder):
            skip = skips.pop()
            lifted = up["relu"](up["bn"](up["conv"](out, skip)))
            out = layer(sparse_cat([lifted, skip]))
        return self.final(out) if self.final is not None else out

    def point_features(self, x: SparseTensor, inverse: Tensor) -> Tensor:
        """Per-point features: the voxel output gathered through the point->voxel index.

        Args:
            x: voxelised input (`Voxelized.to_sparse()`).
            inverse: (N_points,) int64 voxel row of each point (`Voxelized.inverse`).
        Returns:
            (N_points, out_channels) float.
        """
        return self.forward(x).features[inverse]


def _run(stage: nn.ModuleDict, x: SparseTensor) -> SparseTensor:
    return stage["relu"](stage["bn"](stage["conv"](x)))
