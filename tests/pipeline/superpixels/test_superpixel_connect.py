"""The non-collapsing connectivity step and the fast SLIC on noise and textured photographs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import data

from superflow.pipeline.superpixels.settings import FastSlicConfig
from superflow.pipeline.superpixels.slic import slic_fast, slic_reference
from superflow.pipeline.superpixels.slic import effective_downscale
from superflow.pipeline.superpixels.slic_connect import enforce_connectivity


def _noise_jpeg(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Uniform random RGB noise through a JPEG round trip, as a camera file would hold it."""
    noise = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    ok, buffer = cv2.imencode(".jpg", noise)
    assert ok
    return np.ascontiguousarray(cv2.imdecode(buffer, cv2.IMREAD_COLOR)[:, :, ::-1])


def _segments(labels: np.ndarray) -> int:
    return int(np.unique(labels).size)


def test_one_piece_per_label_is_left_alone() -> None:
    labels = np.zeros((20, 30), dtype=np.int64)
    labels[:, 10:] = 7
    labels[8:, 20:] = 3  # 120 pixels, above half a superpixel (100)
    out = enforce_connectivity(labels, n_segments=3)
    assert out.dtype == np.int32 and _segments(out) == 3
    # Same partition: each (old, new) pair maps one to one.
    assert np.unique(labels * 100 + out).size == 3


def test_a_small_island_joins_the_region_around_it() -> None:
    labels = np.zeros((20, 40), dtype=np.int64)
    labels[:, 20:] = 1
    labels[5:8, 5:8] = 1  # 9 pixels of label 1 inside label 0, far below half a superpixel (200)
    out = enforce_connectivity(labels, n_segments=2)
    assert _segments(out) == 2
    assert out[6, 6] == out[0, 0] and out[0, 0] != out[0, 39]


def test_a_label_in_two_large_pieces_becomes_two_segments() -> None:
    labels = np.zeros((20, 60), dtype=np.int64)
    labels[:, 20:40] = 1  # label 0 on both sides of label 1, each piece a full superpixel
    assert _segments(enforce_connectivity(labels, n_segments=3)) == 3


def test_pixel_dust_does_not_collapse_to_one_segment() -> None:
    # Every pixel a piece of its own: skimage's chained merges leave one segment here; pieces that
    # merge and add up their sizes leave segments of at least half a superpixel, about n of them.
    labels = np.random.default_rng(1).integers(0, 50, (60, 100))
    out = enforce_connectivity(labels, n_segments=50)
    area = np.bincount(out.ravel())
    assert 50 // 3 <= area.size <= 2 * 50
    assert area.min() >= 0.5 * labels.size / 50


def test_fast_slic_on_jpeg_noise_keeps_the_reference_count() -> None:
    # 800x450 noise shrinks by 6; the coarse skimage SLIC there used to return a single segment.
    image = _noise_jpeg(450, 800)
    assert effective_downscale(450, 800, FastSlicConfig()) == 6
    fast, reference = slic_fast(image).n_segments, slic_reference(image).n_segments
    assert reference > 50
    assert 0.6 * reference <= fast <= 1.5 * reference


@pytest.mark.parametrize("name", ["astronaut", "coffee", "chelsea", "rocket", "gravel", "brick"])
def test_fast_slic_on_photographs_keeps_the_reference_count(name: str) -> None:
    photo = getattr(data, name)()
    if photo.ndim == 2:
        photo = np.repeat(photo[:, :, None], 3, axis=2)
    image = cv2.resize(photo, (800, 450), interpolation=cv2.INTER_LINEAR)
    fast, reference = slic_fast(image).n_segments, slic_reference(image).n_segments
    assert 0.6 * reference <= fast <= 1.5 * reference, (fast, reference)
