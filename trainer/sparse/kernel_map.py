"""Kernel maps: for each kernel offset, which input row feeds which output row.

A kernel map holds, per kernel offset ``k`` (indexing the flattened kernel, see
`hashing.kernel_offsets`), the input rows ``in_idx`` and output rows ``out_idx`` it connects. A
convolution is then, per offset, ``out[out_idx] += in[in_idx] @ W[k]``. Maps are built with whole-tensor operations (hash,
sort, searchsorted), never with a Python loop over voxels, and cached on the coordinates'
`KernelMapCache`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse import hashing
from superflow.trainer.sparse.scatter import scatter_matrix
from superflow.trainer.sparse.tensor import KernelMapCache


@dataclass(frozen=True, eq=False)
class KernelMap:
    """Input->output row pairs grouped by kernel offset.

    Attributes:
        kernel_ids: kernel index of each non-empty group, increasing.
        counts: number of pairs in each group.
        in_idx: (P,) int64 input rows, group after group.
        out_idx: (P,) int64 output rows, aligned with ``in_idx``.
        num_out: number of output rows.
        identity: kernel index whose map is the identity (the centre of a submanifold kernel), kept
            out of the groups because it is a plain matmul; None when there is none.
        _scatter: the map's `scatter` matrices, built on first use (shared with its `swapped` map).
        _swapped: True for a `swapped` map (its in and out rows are its original's out and in).
    """

    kernel_ids: tuple[int, ...]
    counts: tuple[int, ...]
    in_idx: Tensor
    out_idx: Tensor
    num_out: int
    identity: int | None = None
    _scatter: dict[tuple[str, int, torch.dtype], Tensor] = field(default_factory=dict, repr=False)
    _swapped: bool = False

    def scatter(self, side: str, num_rows: int, dtype: torch.dtype) -> Tensor:
        """`scatter_matrix` of the pairs onto their ``"out"`` or ``"in"`` rows, built once per map.

        Args:
            side: ``"out"`` (the forward's sum into output rows) or ``"in"`` (the backward's sum of
                input gradients).
            num_rows: rows on that side (``num_out``, or the input's row count).
            dtype: dtype of the summed values.
        """
        if side not in ("out", "in"):
            raise TrainerError(f"a kernel map scatters onto 'out' or 'in' rows, not {side!r}")
        # A swapped map shares its original's matrices: its "out" rows are the original's "in" rows.
        key = (side if not self._swapped else {"out": "in", "in": "out"}[side], num_rows, dtype)
        if key not in self._scatter:
            self._scatter[key] = scatter_matrix(self.out_idx if side == "out" else self.in_idx, num_rows, dtype)
        return self._scatter[key]

    @property
    def pairs(self) -> tuple[tuple[int, Tensor, Tensor], ...]:
        """``(k, in_idx_k, out_idx_k)`` per non-empty kernel offset (views, no copy)."""
        ins, outs = torch.split(self.in_idx, self.counts), torch.split(self.out_idx, self.counts)
        return tuple(zip(self.kernel_ids, ins, outs))

    def swapped(self, num_out: int) -> KernelMap:
        """The transposed map (inputs and outputs exchanged), with ``num_out`` output rows."""
        return KernelMap(self.kernel_ids, self.counts, self.out_idx, self.in_idx, num_out, self.identity,
                         self._scatter, not self._swapped)


@dataclass(frozen=True, eq=False)
class Downsampled:
    """Coarse coordinates of a stride-2 conv and the map from the fine rows to them."""

    coords: Tensor  # (M, 4) int64, sorted by key
    kernel_map: KernelMap
    cache: KernelMapCache


def _grouped(
    kernel_index: Tensor, in_idx: Tensor, out_idx: Tensor, volume: int, num_out: int, identity: int | None = None,
    presorted: bool = False,
) -> KernelMap:
    """Sort pairs by kernel index into a `KernelMap` (``presorted``: they already are, stably)."""
    counts = torch.bincount(kernel_index, minlength=volume).tolist()
    ids = tuple(k for k in range(volume) if counts[k] > 0)
    if not presorted:
        order = torch.argsort(kernel_index, stable=True)
        in_idx, out_idx = in_idx[order], out_idx[order]
    return KernelMap(ids, tuple(counts[k] for k in ids), in_idx, out_idx, num_out, identity)


def submanifold_map(coords: Tensor, kernel_size: int, cache: KernelMapCache) -> KernelMap:
    """Map of a stride-1 conv whose output sites are its input sites.

    Output row ``i`` at coordinate ``c`` receives input row ``j`` at ``c + d_k`` through ``W[k]``,
    which is what a dense ``conv3d`` (cross-correlation, padding ``k // 2``) computes at ``c``.

    Args:
        coords: (N, 4) int64 unique rows.
        kernel_size: odd edge length of the cubic kernel.
    """
    if kernel_size % 2 != 1:
        raise TrainerError(f"a submanifold conv needs an odd kernel size, got {kernel_size}")
    cached = cache.get(("sub", kernel_size))
    if cached is not None:
        return cached
    hashing.check_coords(coords)
    if kernel_size == 1:  # the centre tap alone: nothing to search
        hashing.sorted_table(hashing.encode(coords))  # raises on duplicate rows
        return cache.put(("sub", 1), KernelMap((), (), coords.new_zeros(0), coords.new_zeros(0), coords.shape[0], 0))
    for larger in range(kernel_size + 2, 2 * hashing.MARGIN, 2):  # the stem's k = 5 map holds the k = 3 one
        wider = cache.get(("sub", larger))
        if wider is not None:
            return cache.put(("sub", kernel_size), inner_map(wider, larger, kernel_size))
    table = hashing.neighbour_table(hashing.encode(coords), kernel_size)
    centre = table.shape[0] // 2
    table[centre] = -1  # the centre tap is the identity, applied as one plain matmul
    flat = table.view(-1)
    pairs = (flat >= 0).nonzero().squeeze(1)  # offset-major, rows increasing within an offset
    k_pos = torch.div(pairs, coords.shape[0], rounding_mode="floor")
    out_idx = pairs - k_pos * coords.shape[0]
    kmap = _grouped(k_pos, flat.index_select(0, pairs).long(), out_idx, table.shape[0], coords.shape[0],
                    identity=centre, presorted=True)
    return cache.put(("sub", kernel_size), kmap)


def inner_map(kmap: KernelMap, kernel_size: int, inner: int) -> KernelMap:
    """The submanifold map of the smaller odd kernel ``inner`` taken out of ``kmap`` (kernel ``kernel_size``).

    Offsets within ``inner // 2`` of the centre keep their pairs (in the same order) under their index in
    the smaller kernel, which is the map a search with ``inner`` builds.
    """
    shift = (kernel_size - inner) // 2
    ids, counts, ins, outs = [], [], [], []
    for k, in_idx, out_idx in kmap.pairs:
        i, j, l = k // kernel_size**2, (k // kernel_size) % kernel_size, k % kernel_size
        if all(shift <= v < shift + inner for v in (i, j, l)):
            ids.append(((i - shift) * inner + (j - shift)) * inner + (l - shift))
            counts.append(int(in_idx.numel()))
            ins.append(in_idx)
            outs.append(out_idx)
    empty = kmap.in_idx.new_zeros(0)
    return KernelMap(tuple(ids), tuple(counts), torch.cat(ins) if ins else empty, torch.cat(outs) if outs else empty,
                     kmap.num_out, inner**3 // 2)


def downsample(coords: Tensor, cache: KernelMapCache) -> Downsampled:
    """Coarse sites ``unique(floor(c / 2))`` and the kernel-2 stride-2 map onto them.

    Fine row at ``c`` feeds coarse site ``o = floor(c / 2)`` through ``W[k]`` with ``k`` the flattened
    parity ``c - 2 o`` in {0, 1}^3, which is dense ``conv3d(kernel_size=2, stride=2)`` on a grid
    whose origin is even.

    Args:
        coords: (N, 4) int64 unique rows.
    """
    cached = cache.get(("down",))
    if cached is not None:
        return cached
    hashing.check_coords(coords)
    spatial = coords[:, 1:]
    parent_xyz = torch.div(spatial, 2, rounding_mode="floor")
    parent = torch.cat([coords[:, :1], parent_xyz], dim=1)
    unique_keys, inverse = torch.unique(hashing.encode(parent), return_inverse=True)
    coarse = torch.empty((unique_keys.numel(), 4), dtype=torch.int64, device=coords.device)
    coarse[inverse] = parent  # duplicates write the same row
    parity = spatial - 2 * parent_xyz
    kernel_index = (parity[:, 0] * 2 + parity[:, 1]) * 2 + parity[:, 2]
    rows = torch.arange(coords.shape[0], device=coords.device)
    kmap = _grouped(kernel_index, rows, inverse, 8, unique_keys.numel())
    return cache.put(("down",), Downsampled(coarse, kmap, KernelMapCache()))


def upsample_map(coarse: Tensor, fine: Tensor, fine_cache: KernelMapCache) -> KernelMap:
    """Map of a kernel-2 stride-2 transposed conv from ``coarse`` sites onto given ``fine`` sites.

    Fine row at ``c`` receives the coarse row at ``floor(c / 2)`` through ``W[parity(c)]``, which is
    dense ``conv_transpose3d(kernel_size=2, stride=2)`` read at ``c``. A fine site whose parent is not
    active gets nothing (zero output).

    Args:
        coarse: (M, 4) int64 unique rows (the input of the transposed conv).
        fine: (N, 4) int64 unique rows (the output sites).
        fine_cache: the cache of ``fine``; when it holds the downsampling that produced ``coarse``,
            the map is that one transposed and nothing is searched.
    """
    down = fine_cache.get(("down",))
    if down is not None and down.coords is coarse:
        return down.kernel_map.swapped(fine.shape[0])
    hashing.check_coords(coarse)
    hashing.check_coords(fine)
    parent_xyz = torch.div(fine[:, 1:], 2, rounding_mode="floor")
    parent = torch.cat([fine[:, :1], parent_xyz], dim=1)
    coarse_keys = hashing.encode(coarse)
    rows, found = hashing.lookup(coarse_keys, hashing.encode(parent))  # raises on duplicate rows
    parity = fine[:, 1:] - 2 * parent_xyz
    kernel_index = (parity[:, 0] * 2 + parity[:, 1]) * 2 + parity[:, 2]
    out_idx = found.nonzero(as_tuple=True)[0]
    return _grouped(kernel_index[out_idx], rows[out_idx], out_idx, 8, fine.shape[0])
