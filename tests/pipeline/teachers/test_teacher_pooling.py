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


def test_weight_rows_sum_to_counts_and_chunking_does_not_matter() -> None:
    _, segments = _random_view(46, 1, (1, 1), (33, 19), ids=6)
    weights, counts = superpixel_weights(segments, (4, 3), 6, chunk_rows=1)
    torch.testing.assert_close(weights.sum(dim=1), counts.double(), atol=1e-9, rtol=0)
    other, _ = superpixel_weights(segments, (4, 3), 6, chunk_rows=1000)
    torch.testing.assert_close(weights, other, atol=1e-12, rtol=0)
    assert int(counts.sum()) == int((segments >= 0).sum())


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
