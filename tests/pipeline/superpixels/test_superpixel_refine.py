"""Boundary refinement on hand-made cell grids: which pixels may move, and where they go."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.settings import FastSlicConfig
from superflow.pipeline.superpixels.slic_refine import (
    _LAB8_OFFSET,
    _LAB8_SCALE,
    band_cells,
    cell_candidates,
    cluster_centres,
    lab_from_rgb8,
    pair_planes,
    refine_labels,
)


def test_band_and_candidates_follow_the_reach() -> None:
    cells = np.zeros((3, 6), dtype=np.int32)
    cells[:, 3:] = 1
    cells[2, 5] = 2
    # Row 0 sees label 2 (at row 2) only with reach 2.
    np.testing.assert_array_equal(band_cells(cells, 1)[0], [False, False, True, True, False, False])
    np.testing.assert_array_equal(band_cells(cells, 2)[0], [False, True, True, True, True, True])
    # Reach 1 is the four neighbours: cell (1, 4) touches label 2 only at a corner, (1, 5) above it.
    np.testing.assert_array_equal(band_cells(cells, 1)[1], [False, False, True, True, False, True])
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


def test_pair_planes_give_the_slic_distance_difference() -> None:
    # For any pixel, plane(o, k) . [L8, a8, b8, row, col, 1] = D_o - D_k, D computed directly.
    rng = np.random.default_rng(0)
    centres = np.column_stack([rng.uniform(0, 100, 4), rng.uniform(-60, 60, (4, 2)), rng.uniform(0, 900, (4, 2))])
    scale = np.array([1 / 6.0] * 3 + [1 / 98.0] * 2)
    planes = pair_planes(centres.astype(np.float32), scale)
    assert planes.shape == (6, 16)
    raw = np.array([120.0, 140.0, 100.0, 400.0, 700.0, 1.0])  # OpenCV 8-bit Lab and a position
    feature = np.concatenate([raw[:3] * _LAB8_SCALE + _LAB8_OFFSET, raw[3:5]])
    distance = (((feature - centres) * scale) ** 2).sum(axis=1)
    for o in range(4):
        for k in range(4):
            assert planes[:, o * 4 + k] @ raw == pytest.approx(distance[o] - distance[k], rel=1e-4, abs=1e-4)


def test_refinement_needs_a_whole_number_of_cells() -> None:
    image, cells, centres = _edge_case(18)
    with pytest.raises(SuperpixelError, match="exact multiple"):
        refine_labels(image[:15], cells, centres, full_size=(16, 64), step=32.0, compactness=6.0, reach=1)
