"""`torch.nn.Module` wrappers of the sparse convolutions, BatchNorm and ReLU."""

from __future__ import annotations

import math

import torch
from torch import nn

from superflow.trainer.sparse.functional import downsample_conv3d, submanifold_conv3d, upsample_conv3d
from superflow.trainer.sparse.tensor import SparseTensor


class _SparseConvBase(nn.Module):
    """Holds a ``(k**3, C_in, C_out)`` weight and an optional ``(C_out,)`` bias."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, bias: bool) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.out_channels = out_channels
        self.kernel_size = kernel_size
        self.weight = nn.Parameter(torch.empty(kernel_size**3, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Kaiming-normal on fan-out (as MinkowskiEngine's ResNets initialise their convs)."""
        fan_out = self.out_channels * self.weight.shape[0]
        nn.init.normal_(self.weight, std=math.sqrt(2.0 / fan_out))
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def _add_bias(self, out: SparseTensor) -> SparseTensor:
        if self.bias is None:
            return out
        return out.replace_features(out.features + self.bias)

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, "
            f"bias={self.bias is not None}"
        )


class SubmanifoldConv3d(_SparseConvBase):
    """Stride-1 sparse conv whose output sites are the input sites; ``kernel_size`` odd."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, *, bias: bool = False) -> None:
        super().__init__(in_channels, out_channels, kernel_size, bias)

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, C_in) -> (N, C_out) on the same coordinates."""
        return self._add_bias(submanifold_conv3d(x, self.weight, self.kernel_size))


class DownsampleConv3d(_SparseConvBase):
    """Kernel-2 stride-2 sparse conv: coordinates ``floor(c / 2)``, stride doubled."""

    def __init__(self, in_channels: int, out_channels: int, *, bias: bool = False) -> None:
        super().__init__(in_channels, out_channels, 2, bias)

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, C_in) at stride s -> (M, C_out) at stride 2 s."""
        return self._add_bias(downsample_conv3d(x, self.weight))


class UpsampleConv3d(_SparseConvBase):
    """Kernel-2 stride-2 transposed sparse conv onto a stored finer coordinate set."""

    def __init__(self, in_channels: int, out_channels: int, *, bias: bool = False) -> None:
        super().__init__(in_channels, out_channels, 2, bias)

    def forward(self, x: SparseTensor, target: SparseTensor) -> SparseTensor:
        """(M, C_in) at stride 2 s -> (N_target, C_out) on ``target``'s coordinates (stride s)."""
        return self._add_bias(upsample_conv3d(x, self.weight, target))


class SparseBatchNorm(nn.BatchNorm1d):
    """BatchNorm1d over the active voxels' features (inactive sites do not enter the statistics)."""

    def forward(self, x: SparseTensor) -> SparseTensor:  # type: ignore[override]
        """(N, C) -> (N, C)."""
        return x.replace_features(super().forward(x.features))


class SparseReLU(nn.Module):
    """ReLU on the features; never in place, so a tensor kept for a skip connection is safe."""

    def forward(self, x: SparseTensor) -> SparseTensor:
        """(N, C) -> (N, C)."""
        return x.replace_features(torch.relu(x.features))

