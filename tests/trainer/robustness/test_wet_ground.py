"""Wet ground: Fresnel power coefficients against values worked out by hand; the film term
T_a rho_c T_w / (1 - rho_c R_w) at its known limits; no water leaves a road unchanged; a full film dims
the road as P cos(theta) t / theta and keeps far fewer road points than the film term without rho_c and
the bounces did; the blend takes the unclipped reflectivity."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import ranges
from superflow.trainer.robustness.wet_ground import (
    N_AIR, N_WATER, POWER_FACTOR, film_return, fresnel_power, refracted_angle, wet_ground,
)
from tests.trainer.robustness.conftest import CAR, ROAD, context

# Hand values, n_air = 1.0003, n_water = 1.33.
# Normal incidence: R = ((1.0003 - 1.33) / (1.0003 + 1.33))^2 = (-0.3297 / 2.3303)^2 = 0.0200177, T = 0.9799823.
R_NORMAL, T_NORMAL = 0.0200177, 0.9799823
# 60 deg: sin theta' = 1.0003 * 0.8660254 / 1.33 = 0.6513423, cos theta' = 0.7587841;
# R_s = ((1.0003 * 0.5 - 1.33 * 0.7587841) / (1.0003 * 0.5 + 1.33 * 0.7587841))^2 = (-0.5090329 / 1.5093829)^2
R_S_60 = 0.1137422
# R_p = ((1.33 * 0.5 - 1.0003 * 0.7587841) / (1.33 * 0.5 + 1.0003 * 0.7587841))^2 = (-0.0940118 / 1.4240118)^2
R_P_60 = 0.0043585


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


def test_fresnel_power_against_hand_values() -> None:
    f = fresnel_power(np.array([0.0, np.deg2rad(60.0)]), N_AIR, N_WATER)
    assert f.r_s[0] == pytest.approx(R_NORMAL, abs=1e-7) and f.r_p[0] == pytest.approx(R_NORMAL, abs=1e-7)
    assert f.t_s[0] == pytest.approx(T_NORMAL, abs=1e-7) and f.t_p[0] == pytest.approx(T_NORMAL, abs=1e-7)
    assert f.r_s[1] == pytest.approx(R_S_60, abs=1e-7) and f.r_p[1] == pytest.approx(R_P_60, abs=1e-7)
    np.testing.assert_allclose(f.r_s + f.t_s, 1.0, atol=1e-12)  # no absorption at the surface
    np.testing.assert_allclose(f.r_p + f.t_p, 1.0, atol=1e-12)
    refracted = refracted_angle(np.array([np.deg2rad(60.0)]), N_AIR, N_WATER)[0]
    assert refracted == pytest.approx(np.arcsin(0.6513423), abs=1e-7)
    brewster = fresnel_power(np.array([np.arctan(N_WATER / N_AIR)]), N_AIR, N_WATER)  # tan(theta_B) = n2 / n1
    assert brewster.r_p[0] == pytest.approx(0.0, abs=1e-15) and brewster.r_s[0] > 0.05
    back = fresnel_power(np.array([np.deg2rad(60.0)]), N_WATER, N_AIR)  # water -> air: past the critical angle
    assert back.t_s[0] == pytest.approx(0.0, abs=1e-12) and back.r_s[0] == pytest.approx(1.0)
    grazing = fresnel_power(np.array([np.pi / 2]), N_AIR, N_WATER)
    assert grazing.t_s[0] == pytest.approx(0.0, abs=1e-12) and grazing.t_p[0] == pytest.approx(0.0, abs=1e-12)


def test_film_return_at_its_known_limits() -> None:
    # normal incidence, rho_c 0.2: T^2 rho / (1 - rho R) = 0.9799823^2 * 0.2 / (1 - 0.2 * 0.0200177) = 0.1928451
    assert film_return(np.array([0.0]), np.array([0.2]))[0] == pytest.approx(0.1928451, abs=1e-7)
    # a perfect reflector (rho_c 1): T^2 / (1 - R) = T, each bounce's loss is what the surface lets through
    assert film_return(np.array([0.0]), np.array([1.0]))[0] == pytest.approx(T_NORMAL, abs=1e-7)
    # at Brewster's angle p passes both ways unreflected: t_p = 1 * rho * 1 / (1 - 0) = rho, and t_s < rho
    assert film_return(np.array([np.arctan(N_WATER / N_AIR)]), np.array([0.3]))[0] == pytest.approx(0.3, rel=1e-12)


def test_no_water_and_no_noise_floor_changes_nothing() -> None:
    points, labels = _road()
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0, noise_floor=0.0, context=context())
    assert out.num_points == points.shape[0]
    np.testing.assert_allclose(out.points, points, rtol=1e-5, atol=1e-3)


def test_a_full_film_dims_the_road_and_keeps_far_fewer_points_than_before() -> None:
    points, labels = _road()
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0012, noise_floor=0.7, context=context())
    road = labels == ROAD
    r = ranges(points)
    theta = np.arccos(1.8 / r)
    line = 0.002 * r + 0.1
    power_cos = POWER_FACTOR * line * np.cos(theta)
    new = np.minimum(power_cos * film_return(theta, np.full(r.size, 1 / 15)) / theta, points[:, 3] / 255)
    dropped = road & (new <= 0.7 * line * np.cos(theta))
    np.testing.assert_array_equal(out.source, np.flatnonzero(~dropped))
    kept_road = road[out.source]
    np.testing.assert_allclose(out.points[kept_road, 3], 255 * new[out.source[kept_road]], rtol=1e-4)
    np.testing.assert_array_equal(out.points[~kept_road], points[~road])  # the car is untouched
    np.testing.assert_array_equal(out.labels, labels[out.source])
    # the film term as it was before (T_a T_w: no rho_c, no bounces) kept more than half of this road
    into = fresnel_power(theta, N_AIR, N_WATER)
    back = fresnel_power(refracted_angle(theta, N_AIR, N_WATER), N_WATER, N_AIR)
    before = np.minimum(power_cos * np.maximum(into.t_s * back.t_s, into.t_p * back.t_p) / theta, points[:, 3] / 255)
    kept_before = int((road & (before > 0.7 * line * np.cos(theta))).sum())
    assert 0 < kept_road.sum() and 10 * kept_road.sum() <= kept_before and kept_before > road.sum() / 2


def test_the_blend_takes_the_unclipped_reflectivity() -> None:
    # at every range one lane-marking point 16x brighter than the line and 15 black points: the line fit is
    # still I / cos(theta) = 0.002 r + 0.1, so the marking has rho = 16 / 15 > 1 (rho_c = 1 in the film)
    r_xy = np.repeat(np.linspace(6.0, 40.0, 20), 16)
    xyz = np.stack([r_xy, np.zeros(r_xy.size), np.full(r_xy.size, -1.8)], axis=1)
    r = np.linalg.norm(xyz, axis=1)
    cos_theta = 1.8 / r
    bright = np.arange(r.size) % 16 == 0
    intensity = np.where(bright, 16 * (0.002 * r + 0.1) * cos_theta * 255, 0.0)
    points = np.concatenate([xyz, intensity[:, None], np.zeros((r.size, 1))], axis=1).astype(np.float32)
    labels = np.full(r.size, ROAD, dtype=np.uint8)
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.001, noise_floor=0.0, context=context())
    f = 0.001 / 0.0012
    theta = np.arccos(cos_theta)
    through = POWER_FACTOR * (0.002 * r + 0.1) * cos_theta * film_return(theta, np.ones(r.size)) / theta
    expected = np.minimum((1 - f) * points[:, 3] / 255 + f * through, points[:, 3] / 255)
    marks = bright[out.source]
    assert marks.sum() == bright.sum()  # noise floor 0: only the black points (new intensity 0) go
    np.testing.assert_allclose(out.points[marks, 3], 255 * expected[out.source[marks]], rtol=1e-4)
    clipped = (1 - f) * 1.0 * POWER_FACTOR * (0.002 * r + 0.1) * cos_theta + f * through  # rho clipped to 1
    assert np.all(np.abs(clipped - expected)[bright] > 1e-3 * expected[bright])  # which this is not


def test_too_little_ground_leaves_the_scan_unchanged() -> None:
    points, labels = _road(50)
    out = wet_ground(points, labels, np.random.default_rng(0), water_height=0.0012, noise_floor=0.7,
                     context=context(min_ground_points=1000))
    np.testing.assert_array_equal(out.points, points)
