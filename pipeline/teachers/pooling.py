"""Superpixel average pooling of a teacher's feature map, without upsampling it to the image.

The paper's 2D side is: 1x1 conv head (W, b), bilinear upsampling U to the image (align_corners=False),
average over each superpixel S. U is linear and its rows sum to 1, so

    mean_{p in S} (U (W F + b))_p  =  W (A_S F) + b,    A_S = (1/|S|) sum_{p in S} U[p, :]   (1 x h*w)

and the pipeline stores A_S F (E-dim, "pooled teacher features") per superpixel; the trainer's head is
then one (M, E) @ (E, C) matmul. Derivation, costs and the normalisation caveat: docs/FEATURES.md.

U factors per axis (bilinear = row weights x column weights), so each pixel touches at most 2x2 grid
cells. We scatter its four weights into a (M, h*w) table, a few image rows at a time: memory is
O(M*h*w + chunk_rows*W), never O(H*W*E).
"""

from __future__ import annotations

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


def _as_segments(segments: SegmentMap, num_segments: int) -> torch.Tensor:
    """Validate a segment map and return it as a CPU int64 tensor (H, W)."""
    tensor = torch.as_tensor(segments)
    if tensor.ndim != 2:
        raise FeatureError(f"segments must be an (H, W) id map, got shape {tuple(tensor.shape)}")
    if tensor.dtype.is_floating_point or tensor.dtype in (torch.bool, torch.complex64, torch.complex128):
        raise FeatureError(f"segments must hold integer ids, got {tensor.dtype}")
    tensor = tensor.long()  # before min/max: torch has no reductions for uint16/uint32 (16-bit PNG id maps)
    if tensor.numel():
        low, high = int(tensor.min()), int(tensor.max())
        if low < -1 or high >= num_segments:
            raise FeatureError(
                f"segment ids must lie in [0, {num_segments}) or be -1 (ignored); found range [{low}, {high}]. "
                "Pass the id space's num_segments (for per-camera ids, the offset total)"
            )
    return tensor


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
        (weights, counts): (M, h*w) float64 with row s = sum_{p in S} U[p, :] (row sums equal |S|), and
        (M,) int64 pixel counts, both on `device`.
    """
    seg = _as_segments(segments, num_segments)
    height, width = seg.shape
    rows_in, cols_in = grid
    cells = rows_in * cols_in
    y_lo, y_hi, wy_lo, wy_hi = bilinear_axis_weights(height, rows_in, device, align_corners=align_corners)
    x_lo, x_hi, wx_lo, wx_hi = bilinear_axis_weights(width, cols_in, device, align_corners=align_corners)
    table = torch.zeros(num_segments * cells, dtype=torch.float64, device=device)
    counts = torch.zeros(num_segments, dtype=torch.int64, device=device)
    for start in range(0, height, max(1, chunk_rows)):
        chunk = seg[start : start + chunk_rows].to(device)
        ys, xs = (chunk >= 0).nonzero(as_tuple=True)
        ids = chunk[ys, xs]
        ys = ys + start
        counts += torch.bincount(ids, minlength=num_segments)
        base = ids * cells
        for y_idx, y_w in ((y_lo[ys], wy_lo[ys]), (y_hi[ys], wy_hi[ys])):
            row_base = base + y_idx * cols_in
            for x_idx, x_w in ((x_lo[xs], wx_lo[xs]), (x_hi[xs], wx_hi[xs])):
                table.index_add_(0, row_base + x_idx, y_w * x_w)
    return table.view(num_segments, cells), counts


def _as_feature_map(feature_map: torch.Tensor | np.ndarray) -> torch.Tensor:
    tensor = torch.as_tensor(feature_map)
    if tensor.ndim != 3 or not tensor.dtype.is_floating_point:
        raise FeatureError(
            f"feature_map must be a float (E, h, w) map, got shape {tuple(tensor.shape)} dtype {tensor.dtype}"
        )
    return tensor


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
    if not views:
        raise FeatureError("pooled_features_views needs at least one (feature_map, segments) view")
    maps = [_as_feature_map(feature_map) for feature_map, _ in views]
    dims = {m.shape[0] for m in maps}
    if len(dims) != 1:
        raise FeatureError(f"all views must have the same feature dim, got {sorted(dims)}")
    device = maps[0].device
    sums = torch.zeros(num_segments, maps[0].shape[0], dtype=torch.float64, device=device)
    counts = torch.zeros(num_segments, dtype=torch.int64, device=device)
    for feature_map, (_, segments) in zip(maps, views):
        dim, rows, cols = feature_map.shape
        weights, view_counts = superpixel_weights(
            segments, (rows, cols), num_segments, device=device, chunk_rows=chunk_rows, align_corners=align_corners
        )
        # float64: a superpixel's weights sum up to 10^6 pixel contributions; keep the mean exact to ~1e-12.
        sums += weights @ feature_map.to(device).reshape(dim, rows * cols).double().T
        counts += view_counts
    features = sums / counts.clamp(min=1).unsqueeze(1).double()
    return PooledFeatures(features=features.float(), counts=counts)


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
