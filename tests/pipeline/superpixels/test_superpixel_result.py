"""The result type, id relabelling and the backend registry."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.backends import BACKENDS, make_backend
from superflow.pipeline.superpixels.result import (SuperpixelBackend, SuperpixelResult, result_from_doubled_ids,
                                                  result_from_ids, result_from_labels)
from superflow.pipeline.superpixels.settings import SuperpixelConfig
from superflow.pipeline.superpixels.slic import FastSlicBackend, SlicBackend
from superflow.pipeline.superpixels.result import check_image, relabel_contiguous


def test_relabel_keeps_sorted_order_for_small_and_huge_ids() -> None:
    labels = np.array([[5, 5, -2], [9, 5, -2]])
    relabelled, n = relabel_contiguous(labels)
    assert n == 3 and relabelled.dtype == np.int32
    np.testing.assert_array_equal(relabelled, [[1, 1, 0], [2, 1, 0]])
    huge = np.array([[10**12, 3], [3, -(10**12)]])  # too sparse for a lookup table: np.unique path
    relabelled, n = relabel_contiguous(huge)
    np.testing.assert_array_equal(relabelled, [[2, 1], [1, 0]])
    assert n == 3


def test_result_from_labels_counts_areas_and_classes() -> None:
    labels = np.array([[7, 7, 3], [7, 3, 3], [1, 1, 1]])
    classes = np.array([[2, 2, 0], [2, 0, 0], [5, 5, 5]])
    result = result_from_labels(labels, classes)
    np.testing.assert_array_equal(result.segments, [[2, 2, 1], [2, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(result.instance_area, [3, 3, 3])
    assert result.instance_area.dtype == np.int64 and result.segments.dtype == np.int32
    np.testing.assert_array_equal(result.segment_class, [5, 0, 2])
    assert result.class_map.dtype == np.int16 and result.segment_class.dtype == np.int16
    np.testing.assert_array_equal(result.segment_class[result.segments], result.class_map)
    assert result.n_segments == 3 and result.semantic


def test_result_from_ids_equals_result_from_labels_with_every_id_used_or_not() -> None:
    rng = np.random.default_rng(4)
    used = rng.integers(0, 6, (30, 40)).astype(np.int32)
    used[0, :6] = np.arange(6)  # every id of 0..5 present
    gaps = np.where(used == 2, 4, used).astype(np.int32)  # id 2 left unused: relabelled away
    for labels in (used, gaps, used.astype(np.int64)):
        fast, checked = result_from_ids(labels, 6), result_from_labels(labels)
        assert fast.segments.dtype == np.int32 and fast.instance_area.dtype == np.int64
        np.testing.assert_array_equal(fast.segments, checked.segments)
        np.testing.assert_array_equal(fast.instance_area, checked.instance_area)
    assert result_from_ids(gaps, 6).n_segments == 5
    assert result_from_ids(used, 5).n_segments == 6  # an id beyond n: the checked path, same result
    many = (np.arange(60 * 50, dtype=np.int32).reshape(60, 50) % 700)  # above 256 ids: np.bincount's counts
    negative = np.where(used == 0, -1, used).astype(np.int32)  # not ids: relabelled in sorted order
    for labels, n in ((many, 700), (negative, 6)):
        fast, checked = result_from_ids(labels, n), result_from_labels(labels)
        np.testing.assert_array_equal(fast.segments, checked.segments)
        np.testing.assert_array_equal(fast.instance_area, checked.instance_area)


def test_result_from_doubled_ids_equals_counting_the_upsampled_crop() -> None:
    rng = np.random.default_rng(5)
    half = rng.integers(0, 6, (15, 20)).astype(np.int32)
    half[0, :6] = np.arange(6)
    only_dropped = half.copy()
    only_dropped[half == 5] = 4
    only_dropped[-1, 3] = 5  # id 5 lives only in the last half-row, which a crop to 29 rows halves
    lost = only_dropped.copy()
    lost[:, -1] = 5  # ... or only in the last half-column, which a crop to 39 columns halves
    lost[only_dropped == 5] = 0
    for labels in (half, only_dropped, lost):
        for shape in ((30, 40), (29, 40), (30, 39), (29, 39), (28, 37)):
            up = np.repeat(np.repeat(labels, 2, axis=0), 2, axis=1)[: shape[0], : shape[1]]
            fast, checked = result_from_doubled_ids(labels, 6, shape), result_from_labels(up)
            assert fast.segments.dtype == np.int32 and fast.segments.flags.c_contiguous
            np.testing.assert_array_equal(fast.segments, checked.segments)
            np.testing.assert_array_equal(fast.instance_area, checked.instance_area)
    # (28, 37) drops every pixel of id 5 in `lost`: five ids remain, relabelled contiguous.
    assert result_from_doubled_ids(lost, 6, (28, 37)).n_segments == 5
    assert result_from_doubled_ids(half, 5, (30, 40)).n_segments == 6  # an id beyond n: the checked path


def test_result_rejects_gaps_wrong_dtypes_and_half_semantics() -> None:
    segments = np.array([[0, 2]], dtype=np.int32)
    with pytest.raises(SuperpixelError, match="contiguous"):
        SuperpixelResult(segments=segments, instance_area=np.array([1, 0, 1], dtype=np.int64))
    with pytest.raises(SuperpixelError, match="int32"):
        SuperpixelResult(segments=segments.astype(np.int64), instance_area=np.ones(3, np.int64))
    ok = np.array([[0, 1]], dtype=np.int32)
    with pytest.raises(SuperpixelError, match="both"):
        SuperpixelResult(segments=ok, instance_area=np.ones(2, np.int64), class_map=np.zeros((1, 2), np.int16))


def test_check_image_wants_uint8_rgb() -> None:
    check_image(np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(SuperpixelError, match="uint8"):
        check_image(np.zeros((2, 3, 3), np.float32))
    with pytest.raises(SuperpixelError, match=r"\(H, W, 3\)"):
        check_image(np.zeros((2, 3), np.uint8))


def test_registry_builds_backends_and_names_the_known_ones() -> None:
    assert isinstance(make_backend(SuperpixelConfig(backend="slic")), SlicBackend)
    backend = make_backend(SuperpixelConfig())
    assert isinstance(backend, FastSlicBackend) and isinstance(backend, SuperpixelBackend)
    assert backend.name == "slic_fast" and not backend.semantic
    with pytest.raises(SuperpixelError, match=r"known: \['feature_clusters', 'onnx', 'slic', 'slic_fast'\]"):
        make_backend(SuperpixelConfig(backend="seem"))
    with pytest.raises(SuperpixelError, match="model_path"):
        make_backend(SuperpixelConfig(backend="onnx"))
    assert sorted(BACKENDS) == ["feature_clusters", "onnx", "slic", "slic_fast"]
