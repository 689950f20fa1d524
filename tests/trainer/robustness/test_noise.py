"""Crosstalk moves the stated share and ignores it; motion blur shifts everything, labels kept."""

from __future__ import annotations

import numpy as np

from superflow.trainer.robustness.base import IGNORE
from superflow.trainer.robustness.noise import crosstalk, motion_blur
from tests.trainer.robustness.conftest import context, ring_scan


def test_crosstalk_moves_the_stated_share_and_only_it() -> None:
    points, labels = ring_scan()
    out = crosstalk(points, labels, np.random.default_rng(5), fraction=0.03, context=context())
    assert out.num_points == points.shape[0]
    assert int(out.moved.sum()) == int(0.03 * points.shape[0]) == 57
    changed = np.any(out.points[:, :4] != points[:, :4], axis=1)
    np.testing.assert_array_equal(changed, out.moved)
    np.testing.assert_array_equal(out.points[:, 4], points[:, 4])  # rings kept
    assert np.all(out.labels[out.moved] == IGNORE)
    np.testing.assert_array_equal(out.labels[~out.moved], labels[~out.moved])


def test_motion_blur_is_one_shift_plus_small_clipped_jitter() -> None:
    points, labels = ring_scan()
    sigma = 0.3
    out = motion_blur(points, labels, np.random.default_rng(9), trans_std=sigma, context=context())
    offset = out.points[:, :3].astype(np.float64) - points[:, :3]
    jitter = offset - np.median(offset, axis=0)
    assert np.abs(jitter).max() <= 2 * 3 * sigma * 0.1 + 1e-4  # per-point noise is 0.1 sigma (z: 0.05), 3-sigma clipped
    assert 0.5 * 0.1 * sigma < jitter[:, 0].std() < 1.5 * 0.1 * sigma
    assert jitter[:, 2].std() < 0.75 * jitter[:, 0].std()
    np.testing.assert_array_equal(out.labels, labels)
    np.testing.assert_array_equal(out.points[:, 3:], points[:, 3:])
