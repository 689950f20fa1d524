"""Beam missing, cross-sensor, incomplete echo: exactly the stated points go, labels with them."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import RING, CorruptionError
from superflow.trainer.robustness.sensor import (
    beam_missing, beams_to_drop, cross_sensor, cross_sensor_rings, incomplete_echo,
)
from tests.trainer.robustness.conftest import AZIMUTHS, BUS, CAR, POLE, ROAD, context, ring_scan


def _labels_follow(points: np.ndarray, labels: np.ndarray, out) -> None:
    np.testing.assert_array_equal(out.points, points[out.source])
    np.testing.assert_array_equal(out.labels, labels[out.source])
    assert not out.moved.any()


@pytest.mark.parametrize("beams", [8, 16, 24])
def test_beam_missing_drops_exactly_the_drawn_rings(beams: int) -> None:
    points, labels = ring_scan()
    out = beam_missing(points, labels, np.random.default_rng(7), beams=beams, context=context())
    dropped = beams_to_drop(np.random.default_rng(7), beams, context())
    assert dropped.min() >= 2 and dropped.max() <= 28 and dropped.size <= beams
    survivors = set(np.unique(out.points[:, RING]).astype(int))
    assert survivors == set(range(32)) - set(dropped.tolist())
    assert out.num_points == (32 - dropped.size) * AZIMUTHS
    _labels_follow(points, labels, out)


def test_beam_missing_draws_with_replacement_like_robo3d() -> None:
    # 24 draws from 27 rings: a repeat is all but certain (1 - 27!/(3! 27^24)), so fewer rings than 24 go.
    sizes = [beams_to_drop(np.random.default_rng(s), 24, context()).size for s in range(20)]
    assert max(sizes) < 24


def test_cross_sensor_rings_are_robo3ds() -> None:
    assert cross_sensor_rings(8, context()).tolist() == list(range(1, 32, 4))
    assert cross_sensor_rings(16, context()).tolist() == list(range(1, 32, 2))
    kept = sorted(set(range(32)) - set(cross_sensor_rings(24, context()).tolist()))
    assert kept == [0, 5, 9, 13, 17, 21, 25, 29]
    # 64 beams: the same share, ring r goes when r // 2 would go on 32 beams.
    assert cross_sensor_rings(16, context(64)).tolist() == [r for r in range(64) if (r // 2) % 2 == 1]
    with pytest.raises(CorruptionError, match="8, 16 or 24"):
        cross_sensor_rings(12, context())


def test_cross_sensor_keeps_every_other_point_of_the_kept_rings() -> None:
    points, labels = ring_scan()
    out = cross_sensor(points, labels, np.random.default_rng(0), beams=24, context=context())
    kept_rows = np.flatnonzero(np.isin(points[:, RING], [0, 5, 9, 13, 17, 21, 25, 29]))
    np.testing.assert_array_equal(out.source, kept_rows[::2])
    assert out.num_points == 8 * AZIMUTHS // 2
    _labels_follow(points, labels, out)


def test_incomplete_echo_drops_the_stated_share_of_the_stated_classes() -> None:
    points, labels = ring_scan()
    labels = labels.copy()
    labels[np.flatnonzero(labels == POLE)[:8]] = BUS  # 8 bus points: at most 10, so left alone
    counts = {c: int((labels == c).sum()) for c in (ROAD, CAR, BUS, POLE)}
    out = incomplete_echo(points, labels, np.random.default_rng(3), ratio=0.75, context=context())
    after = {c: int((out.labels == c).sum()) for c in counts}
    assert after[CAR] == counts[CAR] - int(counts[CAR] * 0.75)
    assert after[BUS] == counts[BUS] == 8
    assert after[ROAD] == counts[ROAD] and after[POLE] == counts[POLE]
    _labels_follow(points, labels, out)
