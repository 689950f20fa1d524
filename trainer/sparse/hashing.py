"""Pack (batch, x, y, z) into one int64 key and look keys up with a sorted table.

Layout of a key (most significant first): 15 bits batch, 16 bits x, 16 bits y, 16 bits z, each
spatial field biased by 2**15 so that negative coordinates stay non-negative. Sorting keys therefore
sorts voxels lexicographically by (batch, x, y, z), and adding a small offset vector to a coordinate
is adding one constant to its key, as long as no field leaves its 16 bits: hence the margin
`MARGIN` kept free at both ends of the spatial range.
"""

from __future__ import annotations

import itertools

import torch
from torch import Tensor

from superflow.trainer.errors import TrainerError

_FIELD_BITS = 16
_BIAS = 1 << (_FIELD_BITS - 1)
MARGIN = 64
"""Largest kernel offset (in voxels) a key may be shifted by; coordinates keep this far from the edges."""
MAX_BATCH = 1 << 15
SPATIAL_MIN = -_BIAS + MARGIN
SPATIAL_MAX = _BIAS - MARGIN  # exclusive


def check_coords(coords: Tensor) -> None:
    """Raise TrainerError unless every (batch, x, y, z) row fits the key layout.

    Args:
        coords: (N, 4) int64.
    """
    if coords.numel() == 0:
        return
    lo = coords.min(dim=0).values.tolist()
    hi = coords.max(dim=0).values.tolist()
    if lo[0] < 0 or hi[0] >= MAX_BATCH:
        raise TrainerError(f"batch index must be in [0, {MAX_BATCH}); got [{lo[0]}, {hi[0]}]")
    if min(lo[1:]) < SPATIAL_MIN or max(hi[1:]) >= SPATIAL_MAX:
        raise TrainerError(
            f"voxel coordinates must lie in [{SPATIAL_MIN}, {SPATIAL_MAX}); got min {lo[1:]} max "
            f"{hi[1:]}. Crop the point cloud or use a coarser voxel size."
        )


def encode(coords: Tensor) -> Tensor:
    """One int64 key per row.

    Args:
        coords: (N, 4) int64 (batch, x, y, z), already checked with `check_coords`.
    Returns:
        (N,) int64 keys, ordered like the rows' lexicographic order.
    """
    c = coords.long()
    key = c[:, 0] << (3 * _FIELD_BITS)
    key = key | ((c[:, 1] + _BIAS) << (2 * _FIELD_BITS))
    key = key | ((c[:, 2] + _BIAS) << _FIELD_BITS)
    return key | (c[:, 3] + _BIAS)


def encode_offsets(offsets: Tensor) -> Tensor:
    """Key increments of spatial offset vectors.

    Args:
        offsets: (K, 3) int64 (dx, dy, dz) with ``|d| <= MARGIN``.
    Returns:
        (K,) int64 such that ``encode(c + (0, d)) == encode(c) + encode_offsets(d)``.
    """
    o = offsets.long()
    return (o[:, 0] << (2 * _FIELD_BITS)) + (o[:, 1] << _FIELD_BITS) + o[:, 2]


def kernel_offsets(kernel_size: int, device: torch.device | None = None) -> Tensor:
    """All offsets of a cubic kernel, centred for odd sizes and ``0..k-1`` for even sizes.

    The order matches the flattening of a dense ``(k, k, k)`` kernel, i.e. index
    ``(i * k + j) * k + l`` holds offset ``(i, j, l) - k // 2`` (odd) or ``(i, j, l)`` (even).

    Returns:
        (k**3, 3) int64.
    """
    if kernel_size < 1 or kernel_size > 2 * MARGIN:
        raise TrainerError(f"kernel_size must be in [1, {2 * MARGIN}], got {kernel_size}")
    shift = kernel_size // 2 if kernel_size % 2 == 1 else 0
    grid = list(itertools.product(range(kernel_size), repeat=3))
    return torch.tensor(grid, dtype=torch.int64, device=device) - shift


def sorted_table(keys: Tensor) -> tuple[Tensor, Tensor | None]:
    """The keys in increasing order and the permutation that sorts them (None when already sorted).

    Coordinates from `voxelize` and from a downsampling are sorted already; then no sort is paid.

    Raises:
        TrainerError: two rows share a key (a convolution would silently double-count them).
    """
    if keys.numel() < 2:
        return keys, None
    if bool((keys[1:] > keys[:-1]).all()):
        return keys, None
    sorted_keys, perm = torch.sort(keys)
    if bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
        raise TrainerError(
            "SparseTensor coordinates contain duplicate rows; voxelise (superflow.trainer.sparse."
            "voxelize) so each (batch, x, y, z) appears once"
        )
    return sorted_keys, perm


def neighbour_table(keys: Tensor, kernel_size: int) -> Tensor:
    """Row of every input neighbour of every row, for an odd cubic kernel centred on each row.

    One binary search per kernel column (dx, dy) finds where the column's lowest query
    ``(x + dx, y + dy, z - k // 2)`` would sit among the sorted keys; the column's ``k`` queries are
    consecutive keys, so the (at most ``k``) table entries from there on hold all of them. Being a
    neighbour is symmetric (``o`` sees ``i`` at offset ``d`` exactly when ``i`` sees ``o`` at ``-d``), so
    only the columns up to the centre one are searched and each hit also fills its mirror entry:
    ``(k**2 + 1) / 2`` searches instead of ``k**3``, and the same pairs a search per offset finds.

    Args:
        keys: (N,) int64 unique keys (`encode`), any order.
        kernel_size: odd edge length ``k``.
    Returns:
        (k**3, N) int32 (int64 from 2**31 rows on): entry ``[j, o]`` is the row at ``coords[o] +
        kernel_offsets(k)[j]``, or -1 where that site is not active.
    """
    sorted_keys, perm = sorted_table(keys)
    n, side = keys.numel(), kernel_size
    index_dtype = torch.int32 if n < 2**31 - 1 else torch.int64  # half the bytes to fill and scan
    table = torch.full((side**3, n), -1, dtype=index_dtype, device=keys.device)
    if n == 0:
        return table
    steps = torch.arange(side, device=keys.device)
    columns = kernel_offsets(side, device=keys.device)[::side]  # (k**2, 3): every (dx, dy) at dz = -(k // 2)
    centre = (side * side - 1) // 2  # (0, 0): its own mirror
    flat_table = table.view(-1)
    # Flat index ops throughout: CPU advanced indexing on 2-D tensors costs several times more.
    for column, low in enumerate(encode_offsets(columns[:centre + 1]).tolist()):
        first = keys + low  # (N,) lowest query of this column per row
        slots = (torch.searchsorted(sorted_keys, first).unsqueeze(1) + steps).view(-1)  # (N * k,) candidates
        inside = slots < n
        slots.clamp_(max=n - 1)
        dz = sorted_keys.index_select(0, slots) - first.repeat_interleave(side)  # 0..k-1: a key of this column
        hit = ((dz >= 0) & (dz < side) & inside).nonzero().squeeze(1)
        found = slots.index_select(0, hit)
        dz_hit = dz.index_select(0, hit)
        out_rows = torch.div(hit, side, rounding_mode="floor")
        rows = found if perm is None else perm.index_select(0, found)
        flat_table.index_copy_(0, (column * side + dz_hit) * n + out_rows, rows.to(index_dtype))
        if column != centre:  # row `rows` sees row `out_rows` at the opposite offset
            mirror = ((side * side - 1 - column) * side + (side - 1 - dz_hit)) * n + rows
            flat_table.index_copy_(0, mirror, out_rows.to(index_dtype))
    return table


def lookup(table_keys: Tensor, query_keys: Tensor) -> tuple[Tensor, Tensor]:
    """Find each query in a key table.

    Args:
        table_keys: (M,) int64 unique keys, any order (sorted ones are not sorted again).
        query_keys: (...,) int64.
    Returns:
        ``(index, found)``: ``index`` (...,) int64 row of the table holding the query (meaningless
        where not found), ``found`` (...,) bool.
    Raises:
        TrainerError: two table keys are equal (`sorted_table`).
    """
    if table_keys.numel() == 0:
        empty = torch.zeros_like(query_keys)
        return empty, torch.zeros_like(query_keys, dtype=torch.bool)
    sorted_keys, perm = sorted_table(table_keys)
    pos = torch.searchsorted(sorted_keys, query_keys).clamp_(max=sorted_keys.numel() - 1)
    found = sorted_keys[pos] == query_keys
    return (pos if perm is None else perm[pos]), found
