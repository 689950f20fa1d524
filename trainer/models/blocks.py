"""Residual blocks of the sparse ResNets (MinkowskiEngine's BasicBlock and Bottleneck, in pure torch)."""

from __future__ import annotations

from torch import nn

from superflow.trainer.sparse.nn import SparseBatchNorm, SparseReLU, SubmanifoldConv3d
from superflow.trainer.sparse.tensor import SparseTensor


def projection(in_channels: int, out_channels: int) -> nn.Module:
    """1x1x1 conv + BatchNorm for a residual whose width changes."""
    return nn.Sequential(SubmanifoldConv3d(in_channels, out_channels, kernel_size=1), SparseBatchNorm(out_channels))


class BasicBlock(nn.Module):
    """Two 3x3x3 submanifold convs with a residual: (N, C_in) -> (N, planes)."""

    expansion = 1

    def __init__(self, in_channels: int, planes: int) -> None:
        super().__init__()
        self.conv1 = SubmanifoldConv3d(in_channels, planes, 3)
        self.bn1 = SparseBatchNorm(planes)
        self.conv2 = SubmanifoldConv3d(planes, planes, 3)
        self.bn2 = SparseBatchNorm(planes)
        self.relu = SparseReLU()
        out_channels = planes * self.expansion
        self.downsample = projection(in_channels, out_channels) if in_channels != out_channels else None

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, C_in) -> (N, planes) on the same coordinates."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        residual = x if self.downsample is None else self.downsample(x)
        return self.relu(out.replace_features(out.features + residual.features))


class Bottleneck(nn.Module):
    """1x1x1 -> 3x3x3 -> 1x1x1 (x4 width) with a residual: (N, C_in) -> (N, 4 planes)."""

    expansion = 4

    def __init__(self, in_channels: int, planes: int) -> None:
        super().__init__()
        out_channels = planes * self.expansion
        self.conv1 = SubmanifoldConv3d(in_channels, planes, 1)
        self.bn1 = SparseBatchNorm(planes)
        self.conv2 = SubmanifoldConv3d(planes, planes, 3)
        self.bn2 = SparseBatchNorm(planes)
        self.conv3 = SubmanifoldConv3d(planes, out_channels, 1)
        self.bn3 = SparseBatchNorm(out_channels)
        self.relu = SparseReLU()
        self.downsample = projection(in_channels, out_channels) if in_channels != out_channels else None

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, C_in) -> (N, 4 planes) on the same coordinates."""
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        residual = x if self.downsample is None else self.downsample(x)
        return self.relu(out.replace_features(out.features + residual.features))


BLOCKS: dict[str, type[BasicBlock] | type[Bottleneck]] = {"basic": BasicBlock, "bottleneck": Bottleneck}


def make_layer(block: type[BasicBlock] | type[Bottleneck], in_channels: int, planes: int, count: int) -> nn.Sequential:
    """``count`` blocks of ``planes``; the first adapts the width from ``in_channels``."""
    layers = [block(in_channels, planes)]
    layers += [block(planes * block.expansion, planes) for _ in range(count - 1)]
    return nn.Sequential(*layers)
