"""Snow: a flake placed by hand in front of a beam moves its point or dims it as the power profile
says; every unmoved point at or below the noise-threshold curve is dropped, whether or not the snow met
it; the sampled flakes have the stated occupancy and do not overlap; labels follow."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import IGNORE, ScanContext
from superflow.trainer.robustness.snow import (
    DIVERGENCE, SHEET_RADIUS, _channel_flakes, occupancy, rain_rate, scatter_in_snow, snow,
)
from tests.trainer.robustness.conftest import POLE, ROAD, context, ring_scan


def _flakes(rho: list[float], psi: list[float], radius: list[float]) -> dict[str, np.ndarray]:
    """Hand-placed flakes, all in channel 0, in `sample_snowflakes`' layout."""
    rho_a, psi_a, radius_a = (np.asarray(v, dtype=np.float64) for v in (rho, psi, radius))
    order = np.argsort(psi_a)
    rho_a, psi_a, radius_a = rho_a[order], psi_a[order], radius_a[order]
    return {"key": psi_a, "rho": rho_a.astype(np.float32), "radius": radius_a.astype(np.float32), "psi": psi_a,
            "half": np.arcsin(radius_a / rho_a) + DIVERGENCE / 2}


def _three_points() -> tuple[np.ndarray, np.ndarray]:
    # ring 0; at azimuth 0, pi/2 and pi (the last two see no flake), 50 m away, intensity 100
    points = np.array([[50, 0, 0, 100, 0], [0, 50, 0, 100, 0], [-50, 0, 0, 100, 0]], dtype=np.float32)
    return points, np.array([POLE, POLE, ROAD], dtype=np.uint8)


def test_a_flake_that_fills_the_beam_near_the_sensor_takes_the_point() -> None:
    points, labels = _three_points()
    # 2 m away the beam is 6 mm wide: a 1 cm flake on its axis covers all of it (ratio 1)
    out = scatter_in_snow(points, labels, _flakes([2.0], [0.0], [0.01]), np.zeros(1), ScanContext(1, (), ()))
    assert out.num_points == 3 and out.moved.tolist() == [True, False, False]
    np.testing.assert_allclose(out.points[0, :3], [2.0, 0.0, 0.0], atol=1e-6)
    assert out.labels.tolist() == [IGNORE, POLE, ROAD]
    np.testing.assert_array_equal(out.points[1:], points[1:])
    # its intensity is the reflectance the sensor infers: 255 * R^2 * 0.9 * ratio * xi / R^2, clipped
    assert out.points[0, 3] == pytest.approx(min(255 * 0.9, 255))


def test_a_small_far_flake_only_dims_the_target_by_the_two_way_transmission() -> None:
    points, labels = _three_points()
    rho, radius = 30.0, 0.005
    ratio = 2 * radius / (rho * DIVERGENCE)  # the flake is narrower than the 9 cm beam: it covers 2a / w
    out = scatter_in_snow(points, labels, _flakes([rho], [0.0], [radius]), np.zeros(1), ScanContext(1, (), ()))
    assert not out.moved.any() and out.num_points == 3
    assert out.points[0, 3] == pytest.approx(100 * (1 - ratio) ** 2, rel=1e-5)
    np.testing.assert_array_equal(out.points[0, :3], points[0, :3])
    # the pattern turned by pi/2 dims the second point instead
    turned = scatter_in_snow(points, labels, _flakes([rho], [0.0], [radius]), np.array([np.pi / 2]), ScanContext(1, (), ()))
    assert turned.points[0, 3] == 100 and turned.points[1, 3] == pytest.approx(100 * (1 - ratio) ** 2, rel=1e-5)


def test_a_flake_behind_the_target_changes_nothing() -> None:
    points, labels = _three_points()
    out = scatter_in_snow(points, labels, _flakes([60.0], [0.0], [0.01]), np.zeros(1), ScanContext(1, (), ()))
    np.testing.assert_array_equal(out.points, points)


def test_every_unmoved_point_under_the_noise_curve_is_dropped() -> None:
    # ground 1.8 m below at 5..40 m, all of intensity 20: I / cos(theta) = 20 r / 1.8 is a line through 0,
    # so noise floor x line x cos(theta) = 0.7 * 20 = 14 at every ground point, and its quadratic fit is 14
    ground_r = np.linspace(5.0, 40.0, 40)
    ground = np.stack([np.zeros(40), ground_r, np.full(40, -1.8), np.full(40, 20.0), np.zeros(40)], axis=1)
    poles = np.array([[-30, 1, 0, 13, 0], [-30, 2, 0, 15, 0], [-30, 3, 0, 0, 0], [-30, 4, 0, 14.5, 0]])
    taken = np.array([[50, 0, 0, 100, 0]])  # a 0.3 mm flake 2 m out covers 5% of the 6 mm beam and wins
    points = np.concatenate([ground, poles, taken]).astype(np.float32)
    labels = np.array([ROAD] * 40 + [POLE] * 5, dtype=np.uint8)
    ctx = ScanContext(1, (ROAD,), (), min_ground_points=10)
    out = scatter_in_snow(points, labels, _flakes([2.0], [0.0], [0.00015]), np.zeros(1), ctx)
    assert out.moved.tolist() == [False] * 42 + [True]
    # the moved point's intensity is 255 * 0.9 * 0.05 = 11.5, under the curve: moved points always stay
    assert out.points[-1, 3] == pytest.approx(255 * 0.9 * 0.05, rel=1e-3)
    # the poles at 13 and 0 go although no flake meets their beams; 15 and 14.5 stay, as does the ground
    np.testing.assert_array_equal(out.source, np.concatenate([np.arange(40), [41, 43, 44]]))
    np.testing.assert_array_equal(out.points[:42], points[out.source[:42]])
    np.testing.assert_array_equal(out.labels, np.array([ROAD] * 40 + [POLE, POLE, IGNORE], dtype=np.uint8))
    without_ground = scatter_in_snow(points, labels, _flakes([2.0], [0.0], [0.00015]), np.zeros(1),
                                     ScanContext(1, (ROAD,), (), min_ground_points=1000))
    assert without_ground.num_points == points.shape[0]  # no fit: nothing removed


def test_sampled_flakes_fill_the_stated_share_without_overlap() -> None:
    rate, share = rain_rate(2.5, 1.6), occupancy(2.5, 1.6)
    rho, psi, radius = _channel_flakes(np.random.default_rng([42, 0]), rate, share)
    assert radius.max() <= 0.01 and rho.max() <= SHEET_RADIUS
    filled = np.pi * np.sum(radius ** 2) / (np.pi * SHEET_RADIUS ** 2)
    assert filled == pytest.approx(share, rel=0.05)  # flakes within r_1 and the few rejected ones are missing
    xy = np.stack([rho * np.cos(psi), rho * np.sin(psi)], axis=1)
    from scipy.spatial import cKDTree
    pairs = cKDTree(xy).query_pairs(0.02, output_type="ndarray")
    gaps = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1) - radius[pairs[:, 0]] - radius[pairs[:, 1]]
    assert np.all(gaps >= 0)


def test_snow_keeps_or_drops_points_and_labels_follow() -> None:
    points, labels = ring_scan(rings=4, azimuths=400, distance=40.0)
    ctx = context(4, min_ground_points=10)
    out = snow(points, labels, np.random.default_rng(2), snowfall=2.5, velocity=1.6, context=ctx)
    again = snow(points, labels, np.random.default_rng(2), snowfall=2.5, velocity=1.6, context=ctx)
    np.testing.assert_array_equal(out.points, again.points)
    assert out.num_points <= points.shape[0] and out.moved.any()
    np.testing.assert_array_equal(out.labels[~out.moved], labels[out.source[~out.moved]])
    assert np.all(out.labels[out.moved] == IGNORE)
    before = np.linalg.norm(points[out.source[out.moved], :3], axis=1)
    assert np.all(np.linalg.norm(out.points[out.moved, :3], axis=1) < before)  # snow echoes come from in front
    unmoved = ~out.moved
    np.testing.assert_array_equal(out.points[unmoved, :3], points[out.source[unmoved], :3])
    # (an unmoved point may also get brighter: a flake within half a pulse of its target adds to its echo)
