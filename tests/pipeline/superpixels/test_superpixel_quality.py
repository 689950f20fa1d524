"""Quality measures on hand-made label maps whose answers are worked out in the comments."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.quality import (
    achievable_segmentation_accuracy,
    boundary_map,
    boundary_recall,
    n_segments,
    undersegmentation_error,
)


def _halves(height: int, width: int, split: int) -> np.ndarray:
    """Columns < split are 0, the rest 1."""
    labels = np.zeros((height, width), dtype=np.int32)
    labels[:, split:] = 1
    return labels


def test_boundary_map_marks_pixels_whose_right_or_lower_neighbour_differs() -> None:
    labels = np.array([[0, 0, 1], [0, 0, 1], [2, 2, 2]])
    expected = np.array([[False, True, False], [True, True, True], [False, False, False]])
    np.testing.assert_array_equal(boundary_map(labels), expected)


def test_boundary_recall_tolerance_is_chebyshev_radius() -> None:
    truth = _halves(10, 10, 5)  # truth boundary: column 4
    assert boundary_recall(_halves(10, 10, 5), truth) == 1.0
    assert boundary_recall(_halves(10, 10, 7), truth) == 1.0  # boundary at column 6: 2 px away
    assert boundary_recall(_halves(10, 10, 8), truth) == 0.0  # column 7: 3 px away
    assert boundary_recall(_halves(10, 10, 8), truth, tolerance=3) == 1.0
    assert boundary_recall(_halves(10, 10, 6), truth, tolerance=0) == 0.0


def test_boundary_recall_counts_partial_coverage() -> None:
    truth = _halves(10, 10, 5)
    # One superpixel covers rows 0-4, columns 0-4: its boundary is column 4 down to row 4 plus
    # row 4; truth pixels (r, 4) are within 2 px for r = 0..6, so 7 of 10 are recalled.
    segments = np.ones((10, 10), dtype=np.int32)
    segments[:5, :5] = 0
    assert boundary_recall(segments, truth) == pytest.approx(0.7)


def test_boundary_recall_is_one_without_truth_boundaries() -> None:
    assert boundary_recall(_halves(6, 6, 3), np.zeros((6, 6), dtype=np.int32)) == 1.0


def test_asa_and_undersegmentation_on_a_leaking_superpixel() -> None:
    truth = _halves(4, 4, 2)
    segments = _halves(4, 4, 3)  # columns 0-2 leak one column into truth segment 1
    # Superpixel 0: 8 pixels of truth 0, 4 of truth 1 -> majority 8; superpixel 1: 4 pixels of truth 1.
    assert achievable_segmentation_accuracy(segments, truth) == pytest.approx(12 / 16)
    # UE: superpixel 0 adds min(8, 4) + min(4, 8) = 8, superpixel 1 adds min(4, 0) = 0.
    assert undersegmentation_error(segments, truth) == pytest.approx(8 / 16)


def test_single_superpixel_and_one_per_pixel_are_the_extremes() -> None:
    truth = _halves(4, 4, 2)
    whole = np.zeros((4, 4), dtype=np.int32)
    assert achievable_segmentation_accuracy(whole, truth) == pytest.approx(0.5)
    assert undersegmentation_error(whole, truth) == pytest.approx(1.0)
    assert boundary_recall(whole, truth) == 0.0
    pixels = np.arange(16, dtype=np.int32).reshape(4, 4)
    assert achievable_segmentation_accuracy(pixels, truth) == 1.0
    assert undersegmentation_error(pixels, truth) == 0.0
    assert boundary_recall(pixels, truth) == 1.0


def test_label_values_do_not_matter() -> None:
    truth = _halves(4, 4, 2)
    segments = _halves(4, 4, 3)
    renamed_truth = np.where(truth == 0, -7, 10**9).astype(np.int64)
    renamed_segments = np.where(segments == 0, 40000, -3).astype(np.int64)
    assert achievable_segmentation_accuracy(renamed_segments, renamed_truth) == pytest.approx(12 / 16)
    assert undersegmentation_error(renamed_segments, renamed_truth) == pytest.approx(8 / 16)
    assert boundary_recall(renamed_segments, renamed_truth) == boundary_recall(segments, truth)
    assert n_segments(renamed_segments) == 2


def test_mismatched_or_non_integer_maps_raise() -> None:
    with pytest.raises(SuperpixelError, match="same shape"):
        boundary_recall(np.zeros((4, 4), np.int32), np.zeros((4, 5), np.int32))
    with pytest.raises(SuperpixelError, match="integer"):
        achievable_segmentation_accuracy(np.zeros((4, 4), np.float32), np.zeros((4, 4), np.int32))
    with pytest.raises(SuperpixelError, match="tolerance"):
        boundary_recall(np.zeros((4, 4), np.int32), np.zeros((4, 4), np.int32), tolerance=-1)
