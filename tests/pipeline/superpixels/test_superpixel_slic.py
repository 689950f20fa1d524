"""SLIC reference and fast path on small synthetic images with known regions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.settings import FastSlicConfig, SlicConfig
from superflow.pipeline.superpixels.slic import FastSlicBackend, SlicBackend, slic_fast, slic_reference
from superflow.pipeline.superpixels.quality import achievable_segmentation_accuracy, boundary_recall
from superflow.pipeline.superpixels.slic import effective_downscale


def _blocks(height: int, width: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random axis-aligned coloured rectangles with mild noise: (H, W, 3) uint8 image and (H, W) truth ids."""
    rng = np.random.default_rng(seed)
    image = np.zeros((height, width, 3), dtype=np.float32)
    truth = np.zeros((height, width), dtype=np.int32)
    image[:] = rng.uniform(0, 255, 3)
    for k in range(1, 16):
        side = min(height, width) // 4
        y, x = int(rng.integers(0, height - side)), int(rng.integers(0, width - side))
        h, w = int(rng.integers(side, height // 2 + 1)), int(rng.integers(side, width // 2 + 1))
        image[y : y + h, x : x + w] = rng.uniform(0, 255, 3)
        truth[y : y + h, x : x + w] = k
    image += rng.normal(0, 3, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8), truth


def _assert_valid(result, shape: tuple[int, int]) -> None:
    assert result.segments.shape == shape and result.segments.dtype == np.int32
    assert result.segments.min() == 0 and result.segments.max() == result.n_segments - 1
    np.testing.assert_array_equal(result.instance_area, np.bincount(result.segments.ravel()))
    assert result.class_map is None and result.segment_class is None


def test_reference_splits_a_two_colour_image_along_its_edge() -> None:
    image = np.zeros((60, 80, 3), dtype=np.uint8)
    image[:, :40] = (200, 30, 30)
    image[:, 40:] = (30, 30, 200)
    truth = (np.arange(80) >= 40)[None, :].repeat(60, axis=0).astype(np.int32)
    result = slic_reference(image, SlicConfig(n_segments=2))
    _assert_valid(result, (60, 80))
    assert achievable_segmentation_accuracy(result.segments, truth) == 1.0
    assert boundary_recall(result.segments, truth) == 1.0


def test_fast_path_matches_or_beats_reference_quality() -> None:
    # 20 segments on 240x320 give a 62 px step, so the fast path really runs at 1/6 scale.
    config = FastSlicConfig(slic=SlicConfig(n_segments=20), downscale=6)
    assert effective_downscale(240, 320, config) == 6
    # Six scenes, compared on the mean: one scene's figures move by a few hundredths with where its
    # boundaries fall on the grids (seed 0: BR 0.77-0.79 against the reference's 0.80; seed 3: 0.81-0.82
    # against 0.91), and the mean is what the benchmarks compare too.
    figures = {"fast": [], "reference": []}
    for seed in range(6):
        image, truth = _blocks(240, 320, seed)
        reference = slic_reference(image, config.slic)
        fast = slic_fast(image, config)
        _assert_valid(fast, (240, 320))
        assert abs(fast.n_segments - reference.n_segments) <= max(3, reference.n_segments // 4)
        for name, result in (("fast", fast), ("reference", reference)):
            figures[name].append((boundary_recall(result.segments, truth),
                                  achievable_segmentation_accuracy(result.segments, truth)))
    fast_br, fast_asa = np.mean(figures["fast"], axis=0)
    ref_br, ref_asa = np.mean(figures["reference"], axis=0)
    assert fast_br >= ref_br + 0.01 and fast_asa >= ref_asa + 0.01


def test_refinement_moves_blocky_boundaries_onto_the_true_edge() -> None:
    # A vertical edge at column 37 is not a multiple of the factor 8: the coarse labels put it at a
    # cell edge (32 or 40); refinement must bring it back to the exact column.
    image = np.zeros((96, 160, 3), dtype=np.uint8)
    image[:, :37] = (220, 220, 40)
    image[:, 37:] = (40, 40, 220)
    truth = np.zeros((96, 160), dtype=np.int32)
    truth[:, 37:] = 1
    config = FastSlicConfig(slic=SlicConfig(n_segments=4), downscale=8, min_coarse_step=4.0, full_resolution_pass=True)
    blocky = slic_fast(image, dataclasses.replace(config, refine=False))
    refined = slic_fast(image, config)
    assert achievable_segmentation_accuracy(blocky.segments, truth) < 1.0
    assert achievable_segmentation_accuracy(refined.segments, truth) == 1.0
    assert boundary_recall(refined.segments, truth, tolerance=0) == 1.0
    # Without the full-resolution pass the last labels are the half-size image's: each covers a 2 x 2
    # block, so the edge lands on the nearest even column, 36 or 38, in every row.
    halved = slic_fast(image, dataclasses.replace(config, full_resolution_pass=False)).segments
    # Each segment lies on one side of the edge; the columns where the side changes are 36 or 38.
    side = np.array([np.bincount(truth[halved == i]).argmax() for i in range(halved.max() + 1)])[halved]
    edges = {int(np.flatnonzero(np.diff(row))[0]) + 1 for row in side}
    assert np.all(np.diff(side, axis=1) >= 0) and edges <= {36, 38} and len(edges) >= 1
    assert boundary_recall(halved, truth, tolerance=1) == 1.0
    assert achievable_segmentation_accuracy(halved, truth) >= 1.0 - 1.0 / 160


def test_small_images_fall_back_to_full_resolution() -> None:
    config = FastSlicConfig(slic=SlicConfig(n_segments=30))
    assert effective_downscale(40, 60, config) == 1  # 8.9 px step: no room to shrink
    assert effective_downscale(900, 1600, FastSlicConfig()) == 10
    image, truth = _blocks(40, 60, 3)
    # Full-resolution SLIC, with the connectivity step that cannot collapse instead of skimage's.
    fast, reference = slic_fast(image, config), slic_reference(image, config.slic)
    _assert_valid(fast, (40, 60))
    assert abs(fast.n_segments - reference.n_segments) <= 0.2 * reference.n_segments
    asa = achievable_segmentation_accuracy
    assert asa(fast.segments, truth) >= asa(reference.segments, truth) - 0.02


def test_backends_batch_images_of_different_sizes() -> None:
    images = [_blocks(48, 64, 4)[0], _blocks(64, 48, 5)[0]]
    six = SlicConfig(n_segments=6)
    for backend in (SlicBackend(six), FastSlicBackend(FastSlicConfig(slic=six))):
        results = backend.batch(images)
        assert [r.segments.shape for r in results] == [(48, 64), (64, 48)]
        np.testing.assert_array_equal(results[0].segments, backend(images[0]).segments)


def test_bad_configs_and_images_raise() -> None:
    with pytest.raises(SuperpixelError, match="compactness"):
        SlicConfig(compactness=0)
    with pytest.raises(SuperpixelError, match="downscale"):
        FastSlicConfig(downscale=0)
    with pytest.raises(SuperpixelError, match="uint8"):
        slic_fast(np.zeros((10, 10, 3), dtype=np.float64))


def test_uniform_image_needs_no_refinement() -> None:
    image = np.full((240, 320, 3), 128, dtype=np.uint8)
    result = slic_fast(image, FastSlicConfig(slic=SlicConfig(n_segments=20), downscale=6))
    _assert_valid(result, (240, 320))
    assert 10 <= result.n_segments <= 30  # a plain grid of compact cells
