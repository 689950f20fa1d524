"""Superpixel pooling: equal to the naive upsample-then-average path, with and without the 1x1 head."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from superflow.pipeline.base.errors import FeatureError
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.pooling import bilinear_axis_weights, pooled_features, pooled_features_views, superpixel_weights
from superflow.pipeline.teachers.settings import TeacherConfig


def _naive_head_pooling(views, head_w, head_b, num_segments, align_corners=False):  # type: ignore[no-untyped-def]
    """The paper's order: 1x1 conv head, bilinear upsample to the image, mean over each superpixel."""
    sums = torch.zeros(num_segments, head_w.shape[0], dtype=torch.float64)
    counts = torch.zeros(num_segments, dtype=torch.int64)
    for feature_map, segments in views:
        projected = F.conv2d(feature_map[None], head_w[:, :, None, None], head_b)
        up = F.interpolate(projected, size=segments.shape, mode="bilinear", align_corners=align_corners)[0]
        for s in range(num_segments):
            mask = segments == s
            sums[s] += up[:, mask].double().sum(dim=1)
            counts[s] += int(mask.sum())
    return sums / counts.clamp(min=1)[:, None], counts


def _random_view(
    seed: int, dim: int, grid: tuple[int, int], size: tuple[int, int], ids: int
) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    feature_map = torch.randn(dim, *grid, generator=generator)
    segments = torch.randint(-1, ids, size, generator=generator)
    return feature_map, segments


@pytest.mark.parametrize("align_corners", [False, True])
def test_axis_weights_are_torch_bilinear(align_corners: bool) -> None:
    for n_out, n_in in ((23, 4), (5, 9), (7, 7), (900, 16), (1, 3), (4, 1)):
        low, high, w_low, w_high = bilinear_axis_weights(n_out, n_in, align_corners=align_corners)
        dense = torch.zeros(n_out, n_in, dtype=torch.float64)
        dense[torch.arange(n_out), low] += w_low
        dense[torch.arange(n_out), high] += w_high
        eye = torch.eye(n_in, dtype=torch.float64)[None]  # upsample the identity along one axis
        expected = F.interpolate(eye, size=n_out, mode="linear", align_corners=align_corners)[0].T
        torch.testing.assert_close(dense, expected, atol=1e-12, rtol=0)


@pytest.mark.parametrize("align_corners", [False, True])
def test_linearity_identity_with_head_and_absent_segment(align_corners: bool) -> None:
    num_segments, dim, classes = 7, 6, 4
    feature_map, segments = _random_view(41, dim, (5, 7), (37, 53), ids=num_segments - 1)  # id 6 never drawn
    generator = torch.Generator().manual_seed(42)
    head_w, head_b = torch.randn(classes, dim, generator=generator), torch.randn(classes, generator=generator)
    seg_int32 = segments.numpy().astype(np.int32)
    pooled = pooled_features(feature_map, seg_int32, num_segments, align_corners=align_corners)
    expected, counts = _naive_head_pooling([(feature_map, segments)], head_w, head_b, num_segments, align_corners)
    torch.testing.assert_close(pooled.counts, counts)
    assert int(pooled.counts[6]) == 0 and not pooled.features[6].any()
    present = counts > 0
    via_cache = pooled.features.double() @ head_w.double().T + head_b.double()  # W (A_S F) + b
    torch.testing.assert_close(via_cache[present], expected[present], atol=1e-5, rtol=0)
    assert pooled.features.dtype == torch.float32 and pooled.features.shape == (num_segments, dim)


def test_pooled_features_equal_upsample_then_average() -> None:
    feature_map, segments = _random_view(43, 5, (3, 4), (20, 30), ids=4)
    up = F.interpolate(feature_map[None], size=(20, 30), mode="bilinear", align_corners=False)[0]
    pooled = pooled_features(feature_map, segments, 4)
    for s in range(4):
        torch.testing.assert_close(pooled.features[s], up[:, segments == s].mean(dim=1), atol=1e-5, rtol=0)


def test_multiview_pools_one_id_space_weighted_by_pixels() -> None:
    num_segments, dim = 5, 3
    view_a = _random_view(44, dim, (4, 8), (30, 60), ids=num_segments)
    view_b = _random_view(45, dim, (2, 3), (11, 17), ids=3)  # other grid and size; ids 3, 4 only in view a
    head_w, head_b = torch.eye(dim), torch.zeros(dim)
    pooled = pooled_features_views([view_a, view_b], num_segments)
    expected, counts = _naive_head_pooling([view_a, view_b], head_w, head_b, num_segments)
    torch.testing.assert_close(pooled.counts, counts)
    torch.testing.assert_close(pooled.features.double(), expected, atol=1e-5, rtol=0)
    # Not the mean of per-view means: view b (fewer pixels) weighs less.
    mean_a = pooled_features(*view_a, num_segments).features
    per_view_mean = (mean_a + pooled_features(*view_b, num_segments).features) / 2
    assert not torch.allclose(per_view_mean[0], pooled.features[0], atol=1e-3)


def _dense_upsampling(size: tuple[int, int], grid: tuple[int, int], align_corners: bool) -> torch.Tensor:
    """U as a (H*W, h*w) matrix, column c = torch's bilinear upsampling of the one-hot map of cell c."""
    eye = torch.eye(grid[0] * grid[1], dtype=torch.float64).view(-1, 1, *grid)
    columns = F.interpolate(eye, size=size, mode="bilinear", align_corners=align_corners)
    return columns.view(grid[0] * grid[1], -1).T


def _blocky_segments(seed: int, size: tuple[int, int], ids: int) -> torch.Tensor:
    """Rectangles of random ids painted over each other (long runs across several column boxes), an
    ignored (-1) block, and a superpixel of one pixel: id `ids - 1`, drawn nowhere else."""
    rng = np.random.default_rng(seed)
    height, width = size
    segments = np.zeros(size, dtype=np.int64)
    for _ in range(3 * ids):
        y0, x0 = rng.integers(0, height), rng.integers(0, width)
        dy, dx = rng.integers(1, height // 2 + 2), rng.integers(1, width + 1)
        segments[y0 : y0 + dy, x0 : x0 + dx] = rng.integers(0, ids - 2)
    segments[height // 3 : height // 2, : width // 4] = -1
    segments[height - 2, width // 2] = ids - 1
    return torch.from_numpy(segments)


@pytest.mark.parametrize("align_corners", [False, True])
@pytest.mark.parametrize(
    ("size", "grid"),
    [((37, 53), (5, 7)), ((23, 19), (4, 3)), ((9, 11), (1, 1)), ((6, 5), (7, 9)), ((1, 17), (2, 3)), ((31, 1), (4, 2))],
)
def test_weights_are_upsampling_rows_summed_per_superpixel(
    size: tuple[int, int], grid: tuple[int, int], align_corners: bool
) -> None:
    """Known answer: row s of the table is the sum, over the pixels of s, of U's rows as torch builds U
    (upsampled one-hot cells). Odd sizes, a 1 x 1 grid, a grid finer than the image (downsampling), one
    image row or column; blocky and per-pixel random maps; ignored pixels; a one-pixel superpixel; an id
    absent from the image (id 7 of 9)."""
    upsampling = _dense_upsampling(size, grid, align_corners)
    blocky = _blocky_segments(51, size, ids=8)
    blocky[blocky == 7] = 0  # keep the one-pixel id unique even on tiny images
    blocky[-1, -1] = 7
    for segments in (blocky, _random_view(52, 1, (1, 1), size, ids=9)[1]):
        expected = torch.zeros(9, grid[0] * grid[1], dtype=torch.float64)
        flat = segments.reshape(-1)
        expected.index_add_(0, flat[flat >= 0], upsampling[flat >= 0])
        for chunk_rows in (1, 3, 1000):  # the row blocks must not matter
            weights, counts = superpixel_weights(segments, grid, 9, chunk_rows=chunk_rows, align_corners=align_corners)
            assert weights.is_sparse and weights.shape == (9, grid[0] * grid[1])
            torch.testing.assert_close(weights.to_dense(), expected, atol=1e-12, rtol=0)
            torch.testing.assert_close(counts, torch.bincount(flat[flat >= 0], minlength=9))
    assert int(superpixel_weights(blocky, grid, 9)[1][7]) == 1


def test_weight_rows_sum_to_counts_and_absent_ids_stay_empty() -> None:
    segments = _blocky_segments(53, (33, 19), ids=6)
    weights, counts = superpixel_weights(segments, (4, 3), 8)
    dense = weights.to_dense()
    torch.testing.assert_close(dense.sum(dim=1), counts.double(), atol=1e-9, rtol=0)
    assert int(counts.sum()) == int((segments >= 0).sum())
    assert int(counts[6]) == 0 and int(counts[7]) == 0 and not dense[6:].any()  # ids 6, 7: none drawn


def test_a_feature_map_linear_in_x_pools_to_the_mean_column_position() -> None:
    """Known answer without torch's resize: with align_corners=True, a map whose value is its column
    index j upsamples to x (w - 1) / (W - 1) at column x, so a superpixel pools to its mean x times
    that factor; a map linear in the row likewise."""
    height, width, grid = 29, 41, (5, 9)
    segments = _blocky_segments(54, (height, width), ids=7)
    columns = torch.arange(grid[1], dtype=torch.float32).expand(grid)
    rows = torch.arange(grid[0], dtype=torch.float32)[:, None].expand(grid)
    pooled = pooled_features(torch.stack([columns, rows, torch.full(grid, 2.5)]), segments, 7, align_corners=True)
    ys, xs = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    for s in range(7):
        mask = segments == s
        if not mask.any():
            continue
        expected = [xs[mask].double().mean() * (grid[1] - 1) / (width - 1),
                    ys[mask].double().mean() * (grid[0] - 1) / (height - 1), 2.5]
        torch.testing.assert_close(pooled.features[s].double(), torch.tensor(expected, dtype=torch.float64),
                                   atol=1e-6, rtol=0)


@pytest.mark.parametrize("align_corners", [False, True])
def test_blocky_maps_pool_like_upsample_then_average(align_corners: bool) -> None:
    """The naive path on maps with long runs (random maps have runs of ~1 pixel), two views, one of them
    with no superpixel at all (every pixel ignored)."""
    num_segments, dim = 8, 4
    generator = torch.Generator().manual_seed(55)
    view_a = (torch.randn(dim, 5, 7, generator=generator), _blocky_segments(56, (37, 53), ids=num_segments))
    view_b = (torch.randn(dim, 3, 4, generator=generator), torch.full((11, 17), -1))
    pooled = pooled_features_views([view_a, view_b], num_segments, align_corners=align_corners)
    expected, counts = _naive_head_pooling([view_a, view_b], torch.eye(dim), torch.zeros(dim), num_segments,
                                           align_corners)
    torch.testing.assert_close(pooled.counts, counts)
    torch.testing.assert_close(pooled.features.double(), expected, atol=1e-5, rtol=0)
    assert int(counts[num_segments - 1]) == 1  # the one-pixel superpixel


def test_unsigned_id_maps_are_accepted() -> None:
    feature_map, segments = _random_view(48, 2, (2, 3), (9, 13), ids=5)
    segments = segments.clamp(min=0)
    reference = pooled_features(feature_map, segments, 5)
    for dtype in (np.uint8, np.uint16, np.uint32):  # 8- and 16-bit PNG id maps decode to these
        pooled = pooled_features(feature_map, segments.numpy().astype(dtype), 5)
        torch.testing.assert_close(pooled.features, reference.features, atol=0, rtol=0)


@pytest.mark.parametrize(
    ("segments", "message"),
    [
        (np.full((4, 4), 5), r"found range \[5, 5\]"),
        (np.full((4, 4), -2), r"found range \[-2, -2\]"),
        (np.zeros((4, 4), np.float32), "integer ids"),
        (np.zeros((2, 4, 4), np.int64), r"\(H, W\)"),
    ],
)
def test_bad_segment_maps_raise(segments: np.ndarray, message: str) -> None:
    with pytest.raises(FeatureError, match=message):
        pooled_features(torch.zeros(2, 2, 2), segments, 5)
