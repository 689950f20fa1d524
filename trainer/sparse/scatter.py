"""Summing a kernel map's per-pair rows into output rows as one sparse-matrix product (CPU).

A convolution over a kernel map produces one row per (input, output) pair and adds each into its
output row. ``Tensor.index_add_`` does that on a CPU with one small add per pair, serially, and was
half the cost of a training step; the same sum is ``S @ Y`` with ``S`` the (rows x pairs) 0/1 matrix
of the map in CSR form, which MKL computes row by row in parallel. The matrices depend only on the
map, so each is built once and kept on the `KernelMap`, reused by every layer and backward pass on
those coordinates.
"""

from __future__ import annotations

import warnings

import torch
from torch import Tensor


def scatter_matrix(rows: Tensor, num_rows: int, dtype: torch.dtype) -> Tensor:
    """(num_rows, P) CSR matrix of ones with row ``rows[p]`` holding column ``p``.

    ``scatter_matrix(rows, n, dtype) @ y`` equals ``zeros(n, C).index_add_(0, rows, y)``; each row
    sums its pairs in increasing pair order.

    Args:
        rows: (P,) int64 target row of every pair, in ``[0, num_rows)``.
        num_rows: number of target rows.
        dtype: dtype of the values (that of the rows it will multiply).
    """
    index_dtype = torch.int32 if max(rows.numel(), num_rows) < 2**31 - 1 else torch.int64
    order = torch.argsort(rows, stable=True)
    crow = torch.zeros(num_rows + 1, dtype=torch.int64, device=rows.device)
    torch.cumsum(torch.bincount(rows, minlength=num_rows), 0, out=crow[1:])
    values = torch.ones(rows.numel(), dtype=dtype, device=rows.device)
    with warnings.catch_warnings():  # "Sparse CSR tensor support is in beta state", once per process
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(crow.to(index_dtype), order.to(index_dtype), values,
                                       size=(num_rows, rows.numel()), check_invariants=False)


def uses_scatter_matrix(tensor: Tensor) -> bool:
    """True where `scatter_matrix` products beat ``index_add_``: CPU float32/float64 (MKL's kernels)."""
    return tensor.device.type == "cpu" and tensor.dtype in (torch.float32, torch.float64)
