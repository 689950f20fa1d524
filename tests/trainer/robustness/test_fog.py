"""Fog: the integral table against a direct fine quadrature, its peak never past the target; the point
count is kept; a point is scattered exactly when its fog return beats its attenuated echo, and then moves
along its own ray to fog_distance * r / d with intensity resp, unclipped; near points may land behind."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import IGNORE, ranges
from superflow.trainer.robustness.cache import cache_dir
from superflow.trainer.robustness.fog import (
    ALPHAS, BETA_0, C, DISTANCE_NOISE, MAX_FOG_RANGE, TAU_H, fog, fog_table, lookup, overlap,
)
from tests.trainer.robustness.conftest import context, ring_scan


def _soft_return(r_measured: float, r0: float, alpha: float) -> float:
    """P_soft(R) / (C_A P_0 beta) straight from the formula: a fine trapezoid rule over t (20,001 nodes)."""
    t = np.linspace(0.0, 2 * TAU_H, 20_001)
    s = r_measured - C * t / 2
    inside = (s > 0.9) & (s <= r0)
    f = np.where(inside, np.sin(np.pi * t / (2 * TAU_H)) ** 2 * np.exp(-2 * alpha * s) * overlap(s)
                 / np.maximum(s, 0.9) ** 2, 0.0)
    return float(np.trapezoid(f, t))


@pytest.mark.parametrize("alpha", [0.0, 0.06])
def test_fog_table_matches_quadrature(alpha: float) -> None:
    table = fog_table(alpha)
    for r0 in (0.5, 2.0, 5.0, 50.0):
        row = int(round(r0 * 10))
        expected = _soft_return(float(table["fog_distance"][row]), r0, alpha)
        assert table["fog_integral"][row] == pytest.approx(expected, rel=0.03, abs=1e-13)
        # the argmax over R <= r_0 (the profile is zero past the target): no other R returns more
        best = max(_soft_return(R, r0, alpha) for R in np.arange(0.5, r0 + 1e-9, 0.05))
        assert table["fog_integral"][row] >= 0.995 * best
    assert table["fog_integral"][:9].max() == 0.0  # no fog return before r_1 = 0.9 m
    assert np.all(np.diff(table["fog_integral"]) >= -1e-18)  # more fog in front of a farther target
    assert np.all(table["fog_distance"] <= table["r0"] + 1e-9)
    # the unobstructed profile rises to its peak at ~4.7 m (the 1/s^2 and the overlap ramp), so a nearer
    # target's fog peaks at the target itself, and a farther one's at that same peak
    peak = float(table["fog_distance"][-1])
    assert 4.0 < peak < 5.0
    near = (table["r0"] >= 1.0) & (table["r0"] < peak - 0.1)
    np.testing.assert_allclose(table["fog_distance"][near], table["r0"][near], atol=1e-9)
    assert np.all(table["fog_distance"][table["r0"] >= peak] == peak)


def test_lookup_is_cached_with_a_version_in_the_name() -> None:
    first = lookup(0.01)
    files = sorted(p.name for p in cache_dir().glob("fog_integral*alpha0.01_v*.npz"))
    assert files == ["fog_integral_0m_to_200m_step0.1m_tau20ns_alpha0.01_v2.npz"]
    np.testing.assert_array_equal(first["fog_integral"], fog_table(0.01)["fog_integral"])


def _expected(points: np.ndarray, seed: int, beta: float) -> tuple[np.ndarray, ...]:
    """(alpha, scattered, attenuated, response, new range) of a fog run with ``seed``, from the formulas."""
    rng = np.random.default_rng(seed)
    alpha = float(rng.choice(ALPHAS))
    r = ranges(points)
    table = lookup(alpha)
    key = np.round(r * 10).astype(int)
    response = table["fog_integral"][key] * points[:, 3] * r ** 2 * beta / BETA_0
    attenuated = np.round(np.exp(-2 * alpha * r) * points[:, 3])
    scattered = response > attenuated
    d = rng.uniform(r[scattered] - DISTANCE_NOISE, r[scattered] + DISTANCE_NOISE)
    new_range = np.clip(table["fog_distance"][key[scattered]] * r[scattered] / d, -MAX_FOG_RANGE, MAX_FOG_RANGE)
    return alpha, scattered, attenuated, response, new_range


def test_fog_keeps_the_count_and_scatters_as_the_physics_says() -> None:
    points, labels = ring_scan(distance=60.0)
    out = fog(points, labels, np.random.default_rng(11), beta=0.2, context=context())
    _, scattered, attenuated, response, new_range = _expected(points, 11, 0.2)
    assert out.num_points == points.shape[0]
    np.testing.assert_array_equal(out.moved, scattered)
    assert out.moved.any()
    np.testing.assert_allclose(out.points[~out.moved, 3], attenuated[~out.moved])
    np.testing.assert_array_equal(out.points[~out.moved, :3], points[~out.moved, :3])
    assert np.all(out.labels[out.moved] == IGNORE)
    np.testing.assert_array_equal(out.labels[~out.moved], labels[~out.moved])
    np.testing.assert_allclose(out.points[out.moved, 3], response[out.moved], rtol=1e-6)
    assert out.points[out.moved, 3].max() > 255  # the fog return's intensity is not clipped to 255
    moved, before = out.points[out.moved, :3].astype(np.float64), points[out.moved, :3].astype(np.float64)
    r_before = np.linalg.norm(before, axis=1)
    # along its own ray, at fog_distance * r / d (60 m away, d > 50: in front, within 1.2 fog_distance)
    np.testing.assert_allclose(moved, before * (new_range / r_before)[:, None], rtol=1e-5, atol=1e-5)
    assert np.all(new_range > 0) and np.all(new_range < r_before)


def test_near_fog_returns_can_land_behind_the_sensor_and_far_ones_are_capped() -> None:
    # dim points 6..9 m away: with alpha = 0.06 the attenuated echo rounds to 0, so all of them scatter;
    # d ~ U[r - 10, r + 10] is below 0 for (10 - r) / 20 of them (behind the sensor) and near 0 for a few
    seed = next(s for s in range(100) if np.random.default_rng(s).choice(ALPHAS) == 0.06)
    n = 4000
    azimuth = np.linspace(-np.pi, np.pi, n, endpoint=False)
    r = np.linspace(6.0, 9.0, n)
    points = np.stack([r * np.cos(azimuth), r * np.sin(azimuth), np.zeros(n), np.ones(n), np.zeros(n)],
                      axis=1).astype(np.float32)
    labels = np.full(n, 2, dtype=np.uint8)
    out = fog(points, labels, np.random.default_rng(seed), beta=0.05, context=context())
    _, scattered, _, _, new_range = _expected(points, seed, 0.05)
    assert scattered.all() and out.moved.all()
    along = np.sum(out.points[:, :3].astype(np.float64) * points[:, :3], axis=1) / r
    np.testing.assert_allclose(along, new_range, rtol=1e-5, atol=1e-4)
    assert 0.05 < np.mean(along < 0) < 0.25  # behind the sensor, as Robo3D's noise puts them
    capped = np.abs(np.abs(along) - MAX_FOG_RANGE) < 1e-3
    assert capped.any() and np.all(np.abs(along) <= MAX_FOG_RANGE + 1e-3)
    front = fog(points, labels, np.random.default_rng(seed), beta=0.05, context=context(), keep_in_front=True)
    forward = np.sum(front.points[:, :3].astype(np.float64) * points[:, :3], axis=1) / r
    peak = lookup(0.06)["fog_distance"][-1]
    assert np.all(forward > 0) and np.all(forward <= 2 * peak + 1e-4)  # d >= r / 2: within 2 fog_distance


def test_fog_without_intensity_moves_nothing() -> None:
    points, labels = ring_scan(distance=60.0)
    points[:, 3] = 0.0
    out = fog(points, labels, np.random.default_rng(0), beta=0.2, context=context())
    assert not out.moved.any()
