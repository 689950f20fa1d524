"""Exact radius-bounded nearest-neighbour search on a voxel hash grid (numpy, no k-d tree).

Used by temporal voting (paper Sec. 4.4, Algorithm 1, line 7): for every point of scan t, the nearest
point of scan t-1 (or t+1), kept when it is closer than sigma.

Why a grid is exact: reference points are hashed into cubic cells of edge h. A reference point closer
than h to a query differs from it by less than h on every axis, so it lies in the query's cell or one of
the 26 around it. The nearest candidate of those 27 cells is therefore the true nearest neighbour as
soon as its distance is below h. Cells are found by sorting the packed int64 cell keys once per grid
and `searchsorted`-ing the shifted query keys (a shift of the cell is one constant added to its key).

Why several grids: LiDAR density varies by orders of magnitude (centimetres apart near the car, metres
far away), so with h = sigma the 27 cells around a near point hold thousands of candidates. A query
with more than `_CANDIDATE_BUDGET` candidates is first searched on a grid of half the edge, recursively;
it is done there when its nearest candidate is closer than that finer edge, and falls back to the coarser
cells otherwise (rare: a point with many neighbours a few h away but none within h/2).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

_MAX_CELLS_PER_AXIS = 1 << 20
"""Cell coordinates stay below 2**20 per axis, so three of them pack into an int64 key; hence the
finest edge is span / 2**20 (a grid that fine only costs candidates, never exactness)."""
_CANDIDATE_BUDGET = 32
"""Candidates above which a query is first searched on a finer grid (tuned on LiDAR-like scans)."""
_PAIRS_PER_CHUNK = 1 << 21
"""Candidate (query, reference) pairs held at once, bounding memory (~100 MB) whatever the radius."""
_COLUMNS = np.array([(dx, dy, 0) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], dtype=np.int64)
"""The 9 (x, y) neighbour columns; each column's 3 z cells have consecutive keys, hence one sorted range."""


def check_xyz(name: str, xyz: NDArray[np.floating]) -> NDArray[np.float64]:
    """Return ``xyz`` as an (N, 3) float64 array, raising TrainerError on another shape or a non-finite value."""
    points = np.asarray(xyz, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise TrainerError(f"{name} must be (N, 3); got shape {points.shape}")
    if not np.isfinite(points).all():
        raise TrainerError(f"{name} holds NaN or infinite coordinates; drop those points first")
    return points


class _Grid:
    """Reference points sorted by the packed key of their cell of edge ``edge``."""

    def __init__(self, ref: NDArray[np.float64], edge: float, lo: NDArray[np.float64], hi: NDArray[np.float64]):
        self.edge = edge
        # One cell of margin below the minimum keeps every shifted query cell >= 0.
        self.origin = lo - edge
        dims = np.floor((hi - self.origin) / edge).astype(np.int64) + 2
        self.stride = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)
        keys = self._keys(ref)
        self.order = np.argsort(keys, kind="stable")
        self.sorted_keys = keys[self.order]
        self.sorted_ref = ref[self.order]

    def _keys(self, points: NDArray[np.float64]) -> NDArray[np.int64]:
        return np.floor((points - self.origin) / self.edge).astype(np.int64) @ self.stride

    def ranges(self, query: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(Nq, 9) start and count, in the sorted reference, of the 27 cells around every query.

        The z cells -1, 0, +1 of one (x, y) column have consecutive keys, so they form one range: 9
        ranges per query instead of 27. The queries are searched in key order, because `searchsorted`
        is several times faster on sorted needles (it narrows each search from the previous one).
        """
        keys = self._keys(query)
        perm = np.argsort(keys, kind="stable")
        sorted_query_keys = keys[perm]
        starts = np.empty((query.shape[0], _COLUMNS.shape[0]), dtype=np.int64)
        counts = np.empty_like(starts)
        for column, shift in enumerate(_COLUMNS @ self.stride):
            begin = np.searchsorted(self.sorted_keys, sorted_query_keys + (shift - 1), side="left")
            end = np.searchsorted(self.sorted_keys, sorted_query_keys + (shift + 1), side="right")
            starts[perm, column] = begin
            counts[perm, column] = end - begin
        return starts, counts


def _best_candidates(
    query: NDArray[np.float64], grid: _Grid, starts: NDArray[np.int64], counts: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Nearest candidate of the given cell ranges: (Nq,) original reference row (-1: none) and squared distance."""
    index = np.full(query.shape[0], -1, dtype=np.int64)
    dist2 = np.full(query.shape[0], np.inf, dtype=np.float64)
    bound = np.cumsum(counts.sum(axis=1))
    first = 0
    while first < query.shape[0]:
        # Whole queries per chunk, at least one, so that one chunk holds about _PAIRS_PER_CHUNK pairs.
        done = int(bound[first - 1]) if first else 0
        last = max(first + 1, int(np.searchsorted(bound, done + _PAIRS_PER_CHUNK, side="right")))
        last = min(last, query.shape[0])
        _best_in_chunk(query[first:last], grid.sorted_ref, starts[first:last], counts[first:last],
                       index[first:last], dist2[first:last])
        first = last
    found = index >= 0
    index[found] = grid.order[index[found]]
    return index, dist2


def _best_in_chunk(
    query: NDArray[np.float64],
    sorted_ref: NDArray[np.float64],
    starts: NDArray[np.int64],
    counts: NDArray[np.int64],
    index: NDArray[np.int64],
    dist2: NDArray[np.float64],
) -> None:
    """Write into the views ``index`` (sorted reference row) and ``dist2`` the nearest candidate per query."""
    flat_counts = counts.reshape(-1)
    total = int(flat_counts.sum())
    if total == 0:
        return
    # Candidate pairs grouped by query: the 9 column ranges of a query are laid out one after another.
    run_begin = np.repeat(np.cumsum(flat_counts) - flat_counts, flat_counts)
    cand = np.repeat(starts.reshape(-1), flat_counts) + (np.arange(total, dtype=np.int64) - run_begin)
    per_query = counts.sum(axis=1)
    owner = np.repeat(np.arange(query.shape[0], dtype=np.int64), per_query)
    diff = sorted_ref[cand] - query[owner]
    d2 = np.einsum("ij,ij->i", diff, diff)
    has = per_query > 0
    seg_min = np.minimum.reduceat(d2, (np.cumsum(per_query) - per_query)[has])
    # The argmin of a query is its first candidate whose distance equals the query's minimum.
    at_min = np.flatnonzero(d2 == np.repeat(seg_min, per_query[has]))
    first_of_owner = np.ones(at_min.shape[0], dtype=bool)
    first_of_owner[1:] = owner[at_min[1:]] != owner[at_min[:-1]]
    winners = at_min[first_of_owner]
    index[owner[winners]] = cand[winners]
    dist2[owner[winners]] = d2[winners]


def _search(
    query: NDArray[np.float64], ref: NDArray[np.float64], edge: float, bounds: tuple[NDArray, NDArray, float]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Exact nearest reference point of every query whose nearest one is closer than ``edge``.

    Returns (Nq,) reference row and squared distance; for a query whose nearest point is not closer than
    ``edge`` the result is some farther candidate or (-1, inf), which the caller must not trust.
    """
    lo, hi, min_edge = bounds
    grid = _Grid(ref, edge, lo, hi)
    starts, counts = grid.ranges(query)
    heavy = counts.sum(axis=1) > _CANDIDATE_BUDGET
    index = np.full(query.shape[0], -1, dtype=np.int64)
    dist2 = np.full(query.shape[0], np.inf, dtype=np.float64)
    finer = edge / 2.0
    if heavy.any() and finer >= min_edge:
        rows = np.flatnonzero(heavy)
        sub_index, sub_dist2 = _search(query[rows], ref, finer, bounds)
        done = sub_dist2 < finer * finer
        index[rows[done]] = sub_index[done]
        dist2[rows[done]] = sub_dist2[done]
        pending = np.ones(query.shape[0], dtype=bool)
        pending[rows[done]] = False
        todo = np.flatnonzero(pending)
    else:
        todo = np.arange(query.shape[0])
    if todo.size:
        index[todo], dist2[todo] = _best_candidates(query[todo], grid, starts[todo], counts[todo])
    return index, dist2


def nearest_within_radius(
    query: NDArray[np.floating], ref: NDArray[np.floating], radius: float
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Exact nearest reference point of every query point, kept only when it is closer than ``radius``.

    Args:
        query: (Nq, 3) float, e.g. scan t in the global frame.
        ref: (Nr, 3) float, e.g. scan t-1 in the same frame.
        radius: strict bound: a neighbour counts only when its distance is ``< radius``; ``0`` finds none,
            ``inf`` finds the nearest point whatever its distance.
    Returns:
        ``(index, distance)``: (Nq,) int64 row of ``ref`` (-1 where none is closer than ``radius``) and
        (Nq,) float64 Euclidean distance (inf where none). Equidistant candidates are broken arbitrarily.
    Raises:
        TrainerError: a point set is not (N, 3) or holds a non-finite value.
        ConfigError: ``radius`` is negative or NaN.
    """
    query = check_xyz("query", query)
    ref = check_xyz("ref", ref)
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or math.isnan(radius) or radius < 0:
        raise ConfigError(f"radius must be a non-negative number; got {radius!r}")
    if radius == 0 or query.shape[0] == 0 or ref.shape[0] == 0:
        return np.full(query.shape[0], -1, dtype=np.int64), np.full(query.shape[0], np.inf)
    lo = np.minimum(query.min(axis=0), ref.min(axis=0))
    hi = np.maximum(query.max(axis=0), ref.max(axis=0))
    span = float((hi - lo).max())
    if span > 0:
        min_edge = span / (_MAX_CELLS_PER_AXIS - 4)
        # Every distance is at most sqrt(3) * span < 2 * span: a grid that coarse already sees every
        # point, which also makes an infinite radius finite. At most ~21 levels lie below it.
        edge = max(min(float(radius), 2.0 * span), min_edge)
    else:
        # Every point at one place: all distances are 0, and no finer grid would split them.
        min_edge = edge = 1.0
    index, dist2 = _search(query, ref, edge, (lo, hi, min_edge))
    dist = np.sqrt(dist2)
    found = dist < radius
    index[~found] = -1
    dist[~found] = np.inf
    return index, dist
