"""Superpixel average pooling of a teacher's feature map, without upsampling it to the image.

The paper's 2D side is: 1x1 conv head (W, b), bilinear upsampling U to the image (align_corners=False),
average over each superpixel S. U is linear and its rows sum to 1, so

    mean_{p in S} (U (W F + b))_p  =  W (A_S F) + b,    A_S = (1/|S|) sum_{p in S} U[p, :]   (1 x h*w)

and the pipeline stores A_S F (E-dim, "pooled teacher features") per superpixel; the trainer's head is
then one (M, E) @ (E, C) matmul. Derivation, costs and the normalisation caveat: docs/FEATURES.md.

U factors per axis (bilinear = row weights x column weights), so each pixel touches at most 2x2 grid
cells, and the sum of U's rows over a superpixel, |S| A_S, needs no per-pixel scatter: it is built
from *pieces*, runs of one id along an image row inside one column box (the columns that share their two
grid taps), found by a few vectorised passes over the map. Over a piece the row weights are constant
and the column weights add up to two box-local prefix-sum differences, so a piece adds four weights
to the table. Superpixel maps are piecewise constant: a 1600 x 900 SLIC image has 50-75k pieces for
its 1.44M pixels. The table is sparse (a superpixel covers a few cells), so A_S F is one sparse (n, h*w) x dense (h*w, E) product over the n ids
a view holds. Memory is O(n*h*w + chunk_rows*W), never O(H*W*E).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from superflow.pipeline.base.errors import FeatureError

logger = logging.getLogger(__name__)

SegmentMap = np.ndarray | torch.Tensor  # (H, W) integer ids in [0, M), -1 = ignore
DEFAULT_CHUNK_ROWS = 128


@dataclass(frozen=True)
class PooledFeatures:
    """Pooled teacher features of one id space.

    Attributes:
        features: (M, E) float32, A_S F for each superpixel S; all zeros where `counts` is 0.
        counts: (M,) int64, pixels of each superpixel summed over all views.
    """

    features: torch.Tensor
    counts: torch.Tensor


def bilinear_axis_weights(
    n_out: int, n_in: int, device: torch.device | str = "cpu", *, align_corners: bool = False
) -> tuple[torch.Tensor, ...]:
    """One axis of torch's bilinear resize (output size given) as 2 taps per output index.

    align_corners=False (default): output t samples source s = (t + 0.5) * n_in / n_out - 0.5, clamped
    below at 0 (torch's rule); grid and image share their outer edges. align_corners=True (SLidR's
    upsampling): s = t * (n_in - 1) / (n_out - 1); the corner cells' centres sit on the corner pixels.
    Taps floor(s) and floor(s) + 1 (clamped to n_in - 1) get weights 1 - frac and frac.

    Returns:
        (low, high, w_low, w_high): (n_out,) int64 source indices and (n_out,) float64 weights, w_low +
        w_high = 1.
    """
    steps = torch.arange(n_out, dtype=torch.float64, device=device)
    if align_corners:
        source = steps * ((n_in - 1) / (n_out - 1)) if n_out > 1 else torch.zeros_like(steps)
    else:
        source = ((steps + 0.5) * (n_in / n_out) - 0.5).clamp(min=0.0)
    low = source.floor().long().clamp(max=n_in - 1)
    high = (low + 1).clamp(max=n_in - 1)
    w_high = source - low.double()
    return low, high, 1.0 - w_high, w_high


def _as_segments(segments: SegmentMap, num_segments: int) -> tuple[np.ndarray, int, int]:
    """Validate a segment map: (the (H, W) ids as a CPU numpy array of their own integer dtype, the
    smallest id, the largest id); (0, -1) as the range of an empty map."""
    array = segments.detach().cpu().numpy() if isinstance(segments, torch.Tensor) else np.asarray(segments)
    if array.ndim != 2:
        raise FeatureError(f"segments must be an (H, W) id map, got shape {tuple(array.shape)}")
    if array.dtype.kind not in "iu":
        raise FeatureError(f"segments must hold integer ids, got {array.dtype}")
    if not array.size:
        return array, 0, -1
    low, high = int(array.min()), int(array.max())
    if low < -1 or high >= num_segments:
        raise FeatureError(
            f"segment ids must lie in [0, {num_segments}) or be -1 (ignored); found range [{low}, {high}]. "
            "Pass the id space's num_segments (for per-camera ids, the offset total)"
        )
    return array, low, high


@dataclass(frozen=True)
class _Axis:
    """One axis of U in numpy (see bilinear_axis_weights): per image index, the low tap, the step to
    the high tap (0 where both are the last cell) and both weights."""

    low: np.ndarray
    step: np.ndarray
    w_low: np.ndarray
    w_high: np.ndarray

    @classmethod
    def of(cls, n_out: int, n_in: int, align_corners: bool) -> _Axis:
        low, high, w_low, w_high = (t.numpy() for t in bilinear_axis_weights(n_out, n_in, align_corners=align_corners))
        return cls(*_read_only(low, high - low, w_low, w_high))


@dataclass(frozen=True)
class _Columns:
    """The column axis arranged for pieces: where its boxes start, and box-local prefix sums.

    A box is a maximal run of columns with the same taps. excl_*[x] sums a tap's weight over the box's
    columns left of x, incl_*[x] up to x included, so a piece [x0, x] of one box weighs incl[x] -
    excl[x0]. Local sums stay below a box's width, so the difference keeps float64's precision.
    """

    axis: _Axis
    box_start: np.ndarray
    excl_low: np.ndarray
    incl_low: np.ndarray
    excl_high: np.ndarray
    incl_high: np.ndarray

    @classmethod
    def of(cls, width: int, cols_in: int, align_corners: bool) -> _Columns:
        axis = _Axis.of(width, cols_in, align_corners)
        box_start = np.ones(width, dtype=bool)
        box_start[1:] = axis.low[1:] != axis.low[:-1]
        bounds = [*np.flatnonzero(box_start).tolist(), width]
        sums = []
        for weights in (axis.w_low, axis.w_high):
            incl = np.concatenate([np.cumsum(weights[a:b]) for a, b in zip(bounds[:-1], bounds[1:])])
            sums += [incl - weights, incl]
        return cls(axis, *_read_only(box_start, *sums))


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for array in arrays:
        array.flags.writeable = False  # shared through the caches below
    return arrays


@functools.lru_cache(maxsize=16)
def _axes(size: tuple[int, int], grid: tuple[int, int], align_corners: bool) -> tuple[_Axis, _Columns]:
    """Row and column axes of U for an image size and grid (cached: a run has a few camera sizes)."""
    return _Axis.of(size[0], grid[0], align_corners), _Columns.of(size[1], grid[1], align_corners)


def _pieces(chunk: np.ndarray, box_start: np.ndarray) -> tuple[np.ndarray, ...]:
    """The pieces of a block of image rows: maximal runs of one id inside one column box of one row.

    Returns:
        (ids, lengths, rows, x0): (P,) int64 id, pixel count, row within the block and first column of
        each piece; pixels of id -1 form no piece.
    """
    starts_mask = np.empty(chunk.shape, dtype=bool)
    np.not_equal(chunk[:, 1:], chunk[:, :-1], out=starts_mask[:, 1:])
    starts_mask |= box_start  # column 0 starts a box, so no piece crosses a row
    starts = np.flatnonzero(starts_mask)
    lengths = np.empty_like(starts)
    np.subtract(starts[1:], starts[:-1], out=lengths[:-1])
    lengths[-1:] = chunk.size - starts[-1:]
    ids = chunk.reshape(-1)[starts].astype(np.int64)
    if ids.size and ids.min() < 0:
        keep = ids >= 0
        starts, lengths, ids = starts[keep], lengths[keep], ids[keep]
    rows, x0 = np.divmod(starts, chunk.shape[1])
    return ids, lengths, rows, x0


def _add_pieces(table: torch.Tensor, base: np.ndarray, y: np.ndarray, x0: np.ndarray, x1: np.ndarray,
                rows: _Axis, cols: _Columns, cols_in: int) -> None:
    """Add the 2 x 2 tap weights of pieces (row y, columns x0..x1 included) to the flat table at
    base + cell (cell = row tap * cols_in + column tap): a piece's column weights are box-local
    prefix-sum differences, its row weights one value."""
    col_weights = (cols.incl_low[x1] - cols.excl_low[x0], cols.incl_high[x1] - cols.excl_high[x0])
    index = base + rows.low[y] * cols_in + cols.axis.low[x0]
    col_step, row_step = cols.axis.step[x0], rows.step[y] * cols_in
    for row_offset, row_weight in ((0, rows.w_low[y]), (row_step, rows.w_high[y])):
        for col_offset, col_weight in zip((0, col_step), col_weights):
            cells = torch.from_numpy(index + row_offset + col_offset)
            table.index_add_(0, cells, torch.from_numpy(row_weight * col_weight))


def _weight_table(
    seg: np.ndarray, ids: tuple[int, int], grid: tuple[int, int], chunk_rows: int, align_corners: bool
) -> tuple[torch.Tensor, np.ndarray]:
    """The dense (n, h*w) float64 table of sum_{p in S} U[p, :] and the (n,) int64 counts for the n
    ids first..last of `ids`, built a block of `chunk_rows` image rows at a time."""
    first, last = ids
    span, cells = last - first + 1, grid[0] * grid[1]
    rows, cols = _axes(seg.shape, grid, align_corners)
    table = torch.zeros(span * cells, dtype=torch.float64)
    counts = np.zeros(span, dtype=np.int64)
    step = max(1, chunk_rows)
    for start in range(0, seg.shape[0], step):
        piece_ids, lengths, y, x0 = _pieces(seg[start : start + step], cols.box_start)
        piece_ids -= first
        counts += np.bincount(piece_ids, weights=lengths, minlength=span).astype(np.int64)
        _add_pieces(table, piece_ids * cells, y + start, x0, x0 + lengths - 1, rows, cols, grid[1])
    return table.view(span, cells), counts


@dataclass(frozen=True)
class _ViewWeights:
    """One view's weights over the ids it holds: rows first..first + n - 1 of the (M, h*w) matrix."""

    first: int
    weights: torch.Tensor  # (n, h*w) sparse COO float64, coalesced
    counts: torch.Tensor  # (n,) int64


def _view_weights(segments: SegmentMap, grid: tuple[int, int], num_segments: int, chunk_rows: int,
                  align_corners: bool) -> _ViewWeights:
    """Validate one view's segment map and build its weights over the span of ids it holds."""
    seg, low, high = _as_segments(segments, num_segments)
    first = max(low, 0)
    if high < 0:  # no pixel belongs to a superpixel
        table, counts = torch.zeros(0, grid[0] * grid[1], dtype=torch.float64), np.zeros(0, dtype=np.int64)
    else:
        table, counts = _weight_table(seg, (first, high), grid, chunk_rows, align_corners)
    return _ViewWeights(first, table.to_sparse(), torch.from_numpy(counts))


def superpixel_weights(
    segments: SegmentMap,
    grid: tuple[int, int],
    num_segments: int,
    *,
    device: torch.device | str = "cpu",
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    align_corners: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum of U's rows over each superpixel: |S| * A_S, for a feature grid upsampled to the segment map.

    Args:
        segments: (H, W) ids in [0, num_segments), -1 for pixels that belong to no superpixel.
        grid: (h, w) of the feature map.
        num_segments: M, the size of the id space.

    Returns:
        (weights, counts): the (M, h*w) sparse (coalesced COO) float64 matrix with row s = sum_{p in S}
        U[p, :] (row sums equal |S|), and (M,) int64 pixel counts, both on `device`.
    """
    view = _view_weights(segments, grid, num_segments, chunk_rows, align_corners)
    indices = view.weights.indices().clone()
    indices[0] += view.first
    weights = torch.sparse_coo_tensor(indices, view.weights.values(), (num_segments, grid[0] * grid[1]),
                                      is_coalesced=True, check_invariants=False)
    counts = torch.zeros(num_segments, dtype=torch.int64)
    counts[view.first : view.first + len(view.counts)] = view.counts
    return weights.to(device), counts.to(device)


def _as_feature_map(feature_map: torch.Tensor | np.ndarray) -> torch.Tensor:
    tensor = torch.as_tensor(feature_map)
    if tensor.ndim != 3 or not tensor.dtype.is_floating_point:
        raise FeatureError(
            f"feature_map must be a float (E, h, w) map, got shape {tuple(tensor.shape)} dtype {tensor.dtype}"
        )
    return tensor


@dataclass(frozen=True)
class FeatureSums:
    """Summed teacher features of one id space, before the mean: what pooling keeps when the ids are
    merged later (a camera's raw superpixels, merged by `unify`), since sums of sums are exact.

    Attributes:
        sums: (M, E) float64, |S| A_S F for each superpixel S; zeros where `counts` is 0.
        counts: (M,) int64, pixels of each superpixel summed over all views.
    """

    sums: torch.Tensor
    counts: torch.Tensor

    def mean(self) -> PooledFeatures:
        """The pooled features A_S F (float32) of these sums."""
        features = self.sums / self.counts.clamp(min=1).unsqueeze(1).double()
        return PooledFeatures(features=features.float(), counts=self.counts)


def summed_features_views(
    views: Sequence[tuple[torch.Tensor | np.ndarray, SegmentMap]],
    num_segments: int,
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    align_corners: bool = False,
) -> FeatureSums:
    """The float64 sums of `pooled_features_views` (same arguments), before the division by the counts."""
    if not views:
        raise FeatureError("pooling needs at least one (feature_map, segments) view")
    maps = [_as_feature_map(feature_map) for feature_map, _ in views]
    dims = {m.shape[0] for m in maps}
    if len(dims) != 1:
        raise FeatureError(f"all views must have the same feature dim, got {sorted(dims)}")
    device = maps[0].device
    sums = torch.zeros(num_segments, maps[0].shape[0], dtype=torch.float64, device=device)
    counts = torch.zeros(num_segments, dtype=torch.int64, device=device)
    for feature_map, (_, segments) in zip(maps, views):
        dim, rows, cols = feature_map.shape
        view = _view_weights(segments, (rows, cols), num_segments, chunk_rows, align_corners)
        span = slice(view.first, view.first + len(view.counts))
        # (h*w, E) contiguous: sparse.mm is ~20x slower on a transposed view. float64: a superpixel's
        # weights sum up to 10^6 pixel contributions; keep the mean exact to ~1e-12.
        cells_by_dim = feature_map.to(device).reshape(dim, rows * cols).T.contiguous().double()
        sums[span] += torch.sparse.mm(view.weights.to(device), cells_by_dim)
        counts[span] += view.counts.to(device)
    return FeatureSums(sums=sums, counts=counts)


def pooled_features_views(
    views: Sequence[tuple[torch.Tensor | np.ndarray, SegmentMap]],
    num_segments: int,
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    align_corners: bool = False,
) -> PooledFeatures:
    """Pool several views that share one id space: superpixel s averages all its pixels in all views.

    A pixel of view v contributes U_v[p, :] F_v, so each view enters with its pixel count, not with equal
    weight: result_s = sum_v W_{s,v} F_v / sum_v |S_v|. Per-camera ids made disjoint by offsets (SLIC)
    give exactly per-image pooling; semantic ids (one space per sample) pool across cameras.

    Args:
        views: (feature_map (E, h_v, w_v), segments (H_v, W_v)) pairs; E equal across views, grids and
            image sizes may differ. Computation runs on the first feature map's device.
        num_segments: M.
        align_corners: the upsampling convention (see bilinear_axis_weights). False, the default,
            puts each cell's value at its patch's centre.

    Returns:
        PooledFeatures with (M, E) float32 features and (M,) int64 counts, on that device.
    """
    return summed_features_views(views, num_segments, chunk_rows=chunk_rows, align_corners=align_corners).mean()


def pooled_features(
    feature_map: torch.Tensor | np.ndarray,
    segments: SegmentMap,
    num_segments: int,
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    align_corners: bool = False,
) -> PooledFeatures:
    """Pool one (E, h, w) feature map over the superpixels of one (H, W) segment map (see the module doc).

    Equals: F.interpolate(feature_map, (H, W), "bilinear", align_corners=False), then the mean over each
    superpixel's pixels; a superpixel absent from the map gets count 0 and a zero vector.
    """
    return pooled_features_views(
        [(feature_map, segments)], num_segments, chunk_rows=chunk_rows, align_corners=align_corners
    )
