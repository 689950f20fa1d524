"""Boundary refinement on hand-made cell grids: which pixels may move, and where they go."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.settings import FastSlicConfig
from superflow.pipeline.superpixels.slic_refine import (
    _band_pixels,
    _band_pixels_by_search,
    band_cells,
    cell_candidates,
    cluster_centres,
    lab_from_rgb8,
    refine_labels,
)


def test_band_and_candidates_follow_the_reach() -> None:
    cells = np.zeros((3, 6), dtype=np.int32)
    cells[:, 3:] = 1
    cells[2, 5] = 2
    # Row 0 sees label 2 (at row 2) only with reach 2.
    np.testing.assert_array_equal(band_cells(cells, 1)[0], [False, False, True, True, False, False])
    np.testing.assert_array_equal(band_cells(cells, 2)[0], [False, True, True, True, True, True])
    np.testing.assert_array_equal(band_cells(cells, 1)[1], [False, False, True, True, True, True])
    index = np.array([0, 2, 3])  # cells (0, 0), (0, 2), (0, 3) of row 0
    candidates = cell_candidates(cells, index, 1)
    np.testing.assert_array_equal(candidates[:, 0], [0, 0, 0])  # nothing else nearby
    np.testing.assert_array_equal(candidates[:, 1], [0, 1, 1])  # one other label, repeated
    np.testing.assert_array_equal(candidates[:, 2], [1, 0, 0])
    wide = cell_candidates(cells, np.array([3 + 6]), 2)[:, 0]  # cell (1, 3) sees labels 0, 1 and 2
    assert wide[0] == 1 and set(wide[1:]) == {0, 2}


def _edge_case(edge: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 16x64 image, red left of column `edge`, blue from it; coarse 8 px cells split at column 32."""
    image = np.zeros((16, 64, 3), dtype=np.uint8)
    image[:, :edge] = (230, 20, 20)
    image[:, edge:] = (20, 20, 230)
    cells = np.zeros((2, 8), dtype=np.int32)
    cells[:, 4:] = 1
    small = np.zeros((2, 8, 3), dtype=np.uint8)
    small[:, :4] = (230, 20, 20)
    small[:, 4:] = (20, 20, 230)
    return image, cells, cluster_centres(small, cells, (16, 64))


@pytest.mark.parametrize(("reach", "recovered"), [(1, False), (2, True)])
def test_boundary_moves_up_to_reach_cells(reach: int, recovered: bool) -> None:
    # The true edge at column 18 lies 14 px (1.75 cells) left of the coarse boundary at 32.
    image, cells, centres = _edge_case(18)
    labels = refine_labels(image, cells, centres, full_size=(16, 64), step=32.0, compactness=6.0, reach=reach)
    truth = np.zeros((16, 64), dtype=np.int32)
    truth[:, 18:] = 1
    assert labels.dtype == np.int32 and labels.shape == (16, 64)
    assert np.array_equal(labels, truth) == recovered
    if not recovered:  # reach 1 moves the boundary as far as it can, to the band's edge at 24
        assert (labels[:, 24:] == 1).all() and (labels[:, :24] == 0).all()


def test_centres_are_in_full_resolution_pixels() -> None:
    _, _, centres = _edge_case(32)
    # Cell columns 0..3 centre on 1.5 -> full-resolution column (1.5 + 0.5) * 8 - 0.5 = 15.5.
    np.testing.assert_allclose(centres[:, 3], [7.5, 7.5])
    np.testing.assert_allclose(centres[:, 4], [15.5, 47.5])
    np.testing.assert_allclose(centres[0, :3], lab_from_rgb8(np.array([[230, 20, 20]], np.uint8))[0])


def test_reach_must_be_positive() -> None:
    with pytest.raises(SuperpixelError, match="refine_reach"):
        FastSlicConfig(refine_reach=0)


def test_block_shortcut_lists_the_same_band_pixels_as_the_search() -> None:
    band_index = np.array([0, 5, 7, 11])  # cells of a 3x4 grid, each a 2x2 block of a 6x8 image
    fast = sorted(zip(*(a.tolist() for a in _band_pixels(band_index, (3, 4), (6, 8)))))
    searched = sorted(zip(*(a.tolist() for a in _band_pixels_by_search(band_index, (3, 4), (6, 8)))))
    assert fast == searched and len(fast) == 16
    assert (3, 3, 1) in fast  # cell 5 = (1, 1) covers rows 2-3 and columns 2-3
