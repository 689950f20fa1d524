"""Fog: the integral table against a direct fine quadrature; the point count is kept; a point is scattered
exactly when its fog return beats its attenuated echo, and then moves along its own ray."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import IGNORE, ranges
from superflow.trainer.robustness.cache import cache_dir
from superflow.trainer.robustness.fog import (
    ALPHAS, BETA_0, C, MEASURED_OFFSET, TAU_H, fog, fog_table, lookup, overlap,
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
        # the argmax: no other R returns more
        best = max(_soft_return(R, r0, alpha) for R in np.arange(0.5, r0 + 6.0, 0.25))
        assert table["fog_integral"][row] >= 0.97 * best
    assert table["fog_integral"][:9].max() == 0.0  # no fog return before r_1 = 0.9 m
    assert np.all(np.diff(table["fog_integral"]) >= -1e-18)  # more fog in front of a farther target


def test_lookup_is_cached_with_a_version_in_the_name() -> None:
    first = lookup(0.01)
    files = sorted(p.name for p in cache_dir().glob("fog_integral*alpha0.01_v*.npz"))
    assert files == ["fog_integral_0m_to_200m_step0.1m_tau20ns_alpha0.01_v1.npz"]
    np.testing.assert_array_equal(first["fog_integral"], fog_table(0.01)["fog_integral"])


def test_fog_keeps_the_count_and_scatters_as_the_physics_says() -> None:
    points, labels = ring_scan(distance=60.0)
    rng = np.random.default_rng(11)
    out = fog(points, labels, rng, beta=0.05, context=context())
    alpha = float(np.random.default_rng(11).choice(ALPHAS))
    r = ranges(points)
    table = lookup(alpha)
    key = np.round(r * 10).astype(int)
    response = table["fog_integral"][key] * points[:, 3] * r ** 2 * 0.05 / BETA_0
    attenuated = np.round(np.exp(-2 * alpha * r) * points[:, 3])
    assert out.num_points == points.shape[0]
    np.testing.assert_array_equal(out.moved, response > attenuated)
    assert out.moved.any()
    np.testing.assert_allclose(out.points[~out.moved, 3], attenuated[~out.moved])
    np.testing.assert_array_equal(out.points[~out.moved, :3], points[~out.moved, :3])
    assert np.all(out.labels[out.moved] == IGNORE)
    np.testing.assert_array_equal(out.labels[~out.moved], labels[~out.moved])
    moved, before = out.points[out.moved, :3].astype(np.float64), points[out.moved, :3].astype(np.float64)
    direction = moved / np.linalg.norm(moved, axis=1, keepdims=True)
    np.testing.assert_allclose(direction, before / np.linalg.norm(before, axis=1, keepdims=True), atol=1e-5)
    new_range = np.linalg.norm(moved, axis=1)
    fog_range = table["fog_distance"][key[out.moved]] - MEASURED_OFFSET
    assert np.all(new_range <= 2 * fog_range + 1e-4) and np.all(new_range < r[out.moved])


def test_fog_without_intensity_moves_nothing() -> None:
    points, labels = ring_scan(distance=60.0)
    points[:, 3] = 0.0
    out = fog(points, labels, np.random.default_rng(0), beta=0.2, context=context())
    assert not out.moved.any()
