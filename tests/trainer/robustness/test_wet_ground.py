"""Wet ground: Fresnel against the closed form; no water leaves a linear-intensity road unchanged; a
full film dims the road as P cos(theta) t / theta and drops what falls under the noise line."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import ranges
from superflow.trainer.robustness.wet_ground import (
    N_AIR, N_WATER, POWER_FACTOR, fresnel_transmittance, water_transmittance, wet_ground,
)
from tests.trainer.robustness.conftest import CAR, ROAD, context


def _road(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """A flat road 1.8 m below the sensor, 4..80 m ahead; I / cos(theta) = 0.002 r + 0.1 exactly
    (so rho = 1 / 15 everywhere), on the 0..255 scale; plus 20 car points above it."""
    r_xy = np.linspace(4.0, 80.0, n)
    xyz = np.stack([r_xy, np.zeros(n), np.full(n, -1.8)], axis=1)
    r = np.linalg.norm(xyz, axis=1)
    cos_theta = 1.8 / r
    intensity = (0.002 * r + 0.1) * cos_theta * 255
    road = np.concatenate([xyz, intensity[:, None], np.zeros((n, 1))], axis=1)
    car = np.tile([[10.0, 2.0, -0.5, 50.0, 3.0]], (20, 1))
    return (np.concatenate([road, car]).astype(np.float32),
            np.concatenate([np.full(n, ROAD), np.full(20, CAR)]).astype(np.uint8))


def test_fresnel_at_normal_incidence() -> None:
    s, p = fresnel_transmittance(np.array([0.0]), N_AIR, N_WATER)
    expected = 1 - ((N_AIR - N_WATER) / (N_AIR + N_WATER)) ** 2
    assert s[0] == pytest.approx(expected) and p[0] == pytest.approx(expected)
    assert water_transmittance(np.array([0.0]))[0] == pytest.approx(expected ** 2)
    assert water_transmittance(np.array([np.pi / 2 - 1e-9]))[0] == pytest.approx(0.0, abs=1e-6)  # grazing: all reflected


def test_no_water_and_no_noise_floor_changes_nothing() -> None:
    points, labels = _road()
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0, noise_floor=0.0, context=context())
    assert out.num_points == points.shape[0]
    np.testing.assert_allclose(out.points, points, rtol=1e-5, atol=1e-3)


def test_a_full_film_dims_the_road_and_drops_it_under_the_noise_line() -> None:
    points, labels = _road()
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0012, noise_floor=0.7, context=context())
    road = labels == ROAD
    r = ranges(points)
    theta = np.arccos(1.8 / r)
    line = 0.002 * r + 0.1
    new = np.minimum(POWER_FACTOR * line * np.cos(theta) * water_transmittance(theta) / theta, points[:, 3] / 255)
    dropped = road & (new <= 0.7 * line * np.cos(theta))
    assert 0 < dropped.sum() < road.sum()
    np.testing.assert_array_equal(out.source, np.flatnonzero(~dropped))
    kept_road = road[out.source]
    np.testing.assert_allclose(out.points[kept_road, 3], 255 * new[out.source[kept_road]], rtol=1e-4)
    np.testing.assert_array_equal(out.points[~kept_road], points[~road])  # the car is untouched
    np.testing.assert_array_equal(out.labels, labels[out.source])


def test_too_little_ground_leaves_the_scan_unchanged() -> None:
    points, labels = _road(50)
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0012, noise_floor=0.7,
                     context=context(min_ground_points=1000))
    np.testing.assert_array_equal(out.points, points)
