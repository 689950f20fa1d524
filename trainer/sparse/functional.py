"""Sparse convolutions as gather -> matmul -> scatter-add over a kernel map.

Weights are ``(K, C_in, C_out)`` with ``K = k**3`` flattened like a dense ``(k, k, k)`` kernel
(`hashing.kernel_offsets`). To compare with dense torch ops: a ``conv3d`` weight ``(C_out, C_in, k, k,
k)`` is ``w.flatten(2).permute(2, 1, 0)`` here, a ``conv_transpose3d`` weight ``(C_in, C_out, 2, 2, 2)``
is ``w.flatten(2).permute(2, 0, 1)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse import kernel_map as km
from superflow.trainer.sparse.scatter import uses_scatter_matrix
from superflow.trainer.sparse.tensor import SparseTensor


class _KernelMapConv(torch.autograd.Function):
    """Gather -> matmul -> scatter-add per kernel offset, with a hand-written backward.

    Autograd through the same ops would keep every offset's gathered input alive until the backward
    (about ``neighbours x N x C_in`` floats per conv) and build one full-size zero gradient per
    offset; this backward re-gathers from the saved features instead and accumulates into a single
    buffer. Measured on 30k LiDAR voxels (32 ch, 1 thread) it is as fast as plain autograd.
    """

    @staticmethod
    def forward(ctx: Any, features: Tensor, weight: Tensor, kmap: km.KernelMap) -> Tensor:
        ctx.kmap = kmap
        ctx.save_for_backward(features, weight)
        if uses_scatter_matrix(features) and not torch.is_autocast_enabled("cpu"):
            return _forward_summed(features, weight, kmap)
        # Under autocast the matmuls return fp16/bf16; the sum over up to k**3 offsets is accumulated
        # in float32 (a bf16 running sum keeps 8 bits) and returned in the products' dtype.
        out = features @ weight[kmap.identity] if kmap.identity is not None else None
        dtype = out.dtype if out is not None else (features[:0] @ weight[0]).dtype
        if out is None:
            out = torch.zeros((kmap.num_out, weight.shape[2]), dtype=_accumulator(dtype), device=features.device)
        out = out.to(_accumulator(dtype))  # no copy in float32
        for k, in_idx, out_idx in kmap.pairs:
            out.index_add_(0, out_idx, (features.index_select(0, in_idx) @ weight[k]).to(out.dtype))
        return out.to(dtype)

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, grad_out: Tensor) -> tuple[Tensor | None, Tensor | None, None]:
        features, weight = ctx.saved_tensors
        kmap: km.KernelMap = ctx.kmap
        if uses_scatter_matrix(grad_out) and grad_out.dtype == features.dtype == weight.dtype:
            return _backward_summed(ctx, grad_out, features, weight, kmap)
        # Compute in the output's dtype (fp16/bf16 under AMP); accumulate the input gradient in float32
        # when the inputs are 16-bit, and return it in their dtype.
        w = weight.to(grad_out.dtype)
        acc = _accumulator(features.dtype)
        grad_features = torch.zeros_like(features, dtype=acc) if ctx.needs_input_grad[0] else None
        grad_weight = torch.zeros_like(weight) if ctx.needs_input_grad[1] else None
        if kmap.identity is not None:
            if grad_features is not None:
                grad_features += grad_out @ w[kmap.identity].T
            if grad_weight is not None:
                grad_weight[kmap.identity] = features.to(grad_out.dtype).T @ grad_out
        for k, in_idx, out_idx in kmap.pairs:
            g = grad_out.index_select(0, out_idx)
            if grad_features is not None:
                grad_features.index_add_(0, in_idx, (g @ w[k].T).to(grad_features.dtype))
            if grad_weight is not None:
                grad_weight[k] = features.index_select(0, in_idx).to(g.dtype).T @ g
        if grad_features is not None:
            grad_features = grad_features.to(features.dtype)
        return grad_features, grad_weight, None


def _per_pair(rows: Tensor, weight: Tensor, kmap: km.KernelMap, transpose: bool = False) -> Tensor:
    """(P, C) ``rows[p] @ W[k(p)]`` (``W[k]^T`` when ``transpose``) for the pairs of every offset.

    Each offset's product is written straight into its rows of the result (no concatenation copy).
    """
    width = weight.shape[1] if transpose else weight.shape[2]
    out = rows.new_empty((rows.shape[0], width))
    for k, piece, target in zip(kmap.kernel_ids, torch.split(rows, kmap.counts), torch.split(out, kmap.counts)):
        torch.mm(piece, weight[k].T if transpose else weight[k], out=target)
    return out


def _forward_summed(features: Tensor, weight: Tensor, kmap: km.KernelMap) -> Tensor:
    """The forward with all pairs' products summed into their output rows by one sparse product."""
    if not kmap.counts:
        return features @ weight[kmap.identity] if kmap.identity is not None else (
            features.new_zeros((kmap.num_out, weight.shape[2])))
    products = _per_pair(features.index_select(0, kmap.in_idx), weight, kmap)
    summed = kmap.scatter("out", kmap.num_out, products.dtype)
    if kmap.identity is None:
        return summed @ products
    return torch.addmm(features @ weight[kmap.identity], summed, products)


def _backward_summed(
    ctx: Any, grad_out: Tensor, features: Tensor, weight: Tensor, kmap: km.KernelMap
) -> tuple[Tensor | None, Tensor | None, None]:
    """The backward of `_forward_summed`: per-pair gradients gathered once, input gradients summed sparsely."""
    grad_features = grad_out @ weight[kmap.identity].T if kmap.identity is not None else None
    grad_weight = torch.zeros_like(weight) if ctx.needs_input_grad[1] else None
    if grad_weight is not None and kmap.identity is not None:
        grad_weight[kmap.identity] = features.T @ grad_out
    if not kmap.counts:
        if grad_features is None and ctx.needs_input_grad[0]:
            grad_features = torch.zeros_like(features)
        return grad_features if ctx.needs_input_grad[0] else None, grad_weight, None
    pair_grads = grad_out.index_select(0, kmap.out_idx)
    if grad_weight is not None:
        inputs = torch.split(features.index_select(0, kmap.in_idx), kmap.counts)
        for k, x, g in zip(kmap.kernel_ids, inputs, torch.split(pair_grads, kmap.counts)):
            grad_weight[k] = x.T @ g
    if not ctx.needs_input_grad[0]:
        return None, grad_weight, None
    summed = kmap.scatter("in", features.shape[0], features.dtype)
    per_pair = _per_pair(pair_grads, weight, kmap, transpose=True)
    grad_features = summed @ per_pair if grad_features is None else torch.addmm(grad_features, summed, per_pair)
    return grad_features, grad_weight, None


def _accumulator(dtype: torch.dtype) -> torch.dtype:
    """float32 for the 16-bit float dtypes of autocast, else ``dtype`` itself."""
    return torch.float32 if dtype in (torch.float16, torch.bfloat16) else dtype


def apply_kernel_map(features: Tensor, weight: Tensor, kmap: km.KernelMap) -> Tensor:
    """``out[o] = sum_k sum_{(i, o) in map_k} features[i] @ weight[k]``.

    Args:
        features: (N_in, C_in) float.
        weight: (K, C_in, C_out) float, same dtype and device as ``features``.
        kmap: the kernel map onto ``kmap.num_out`` rows.
    Returns:
        (num_out, C_out) float; differentiable (once) w.r.t. ``features`` and ``weight``.
    """
    if weight.dim() != 3 or weight.shape[1] != features.shape[1]:
        raise TrainerError(
            f"weight must be (K, C_in={features.shape[1]}, C_out); got {tuple(weight.shape)}"
        )
    if weight.dtype != features.dtype and not torch.is_autocast_enabled(features.device.type):
        raise TrainerError(f"weight is {weight.dtype} but features are {features.dtype}; cast one of them")
    return _KernelMapConv.apply(features, weight, kmap)


def _check_kernel(weight: Tensor, kernel_size: int) -> None:
    if weight.dim() != 3 or weight.shape[0] != kernel_size**3:
        raise TrainerError(
            f"a kernel of size {kernel_size} needs a ({kernel_size**3}, C_in, C_out) weight; got "
            f"{tuple(weight.shape)}"
        )


def submanifold_conv3d(x: SparseTensor, weight: Tensor, kernel_size: int = 3) -> SparseTensor:
    """Stride-1 conv evaluated only at the active sites (output coords = input coords).

    Args:
        x: (N, C_in) sparse tensor.
        weight: (kernel_size**3, C_in, C_out).
        kernel_size: odd cubic kernel edge (1, 3, 5, ...).
    Returns:
        (N, C_out) on ``x``'s coordinates, stride and cache.
    """
    _check_kernel(weight, kernel_size)
    kmap = km.submanifold_map(x.coords, kernel_size, x.cache)
    return x.replace_features(apply_kernel_map(x.features, weight, kmap))


def downsample_conv3d(x: SparseTensor, weight: Tensor) -> SparseTensor:
    """Kernel-2 stride-2 conv onto ``unique(floor(coords / 2))``.

    Args:
        x: (N, C_in) sparse tensor at stride s.
        weight: (8, C_in, C_out).
    Returns:
        (M, C_out) at stride 2 s, rows sorted by (batch, x, y, z).
    """
    _check_kernel(weight, 2)
    down = km.downsample(x.coords, x.cache)
    feats = apply_kernel_map(x.features, weight, down.kernel_map)
    return SparseTensor(feats, down.coords, x.stride * 2, down.cache)


def upsample_conv3d(x: SparseTensor, weight: Tensor, target: SparseTensor) -> SparseTensor:
    """Kernel-2 stride-2 transposed conv back onto the finer coordinates of ``target``.

    Args:
        x: (M, C_in) sparse tensor at stride 2 s.
        weight: (8, C_in, C_out).
        target: a tensor at stride s whose coordinates (usually the skip connection's) receive the
            output; only its coordinates, stride and cache are used.
    Returns:
        (N_target, C_out) aligned row for row with ``target``.
    """
    _check_kernel(weight, 2)
    if x.stride != 2 * target.stride:
        raise TrainerError(
            f"upsampling goes from stride {x.stride} to {x.stride // 2}, but the target has stride "
            f"{target.stride}; pass the skip tensor of the matching level"
        )
    kmap = km.upsample_map(x.coords, target.coords, target.cache)
    return target.replace_features(apply_kernel_map(x.features, weight, kmap))


def sparse_cat(tensors: list[SparseTensor]) -> SparseTensor:
    """Concatenate features of tensors that share one coordinate set (UNet skip connections).

    Returns:
        (N, sum C_i) on the first tensor's coordinates.
    """
    if not tensors:
        raise TrainerError("sparse_cat needs at least one tensor")
    first = tensors[0]
    for other in tensors[1:]:
        same = other.coords is first.coords or (
            other.coords.shape == first.coords.shape and torch.equal(other.coords, first.coords)
        )
        if not same or other.stride != first.stride:
            raise TrainerError("sparse_cat needs tensors on identical coordinates and stride")
    return dataclasses.replace(first, features=torch.cat([t.features for t in tensors], dim=1))
