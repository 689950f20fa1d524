"""The shared ground fit: incident angles on flat ground and the least-squares laser line."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import ranges
from superflow.trainer.robustness.ground import MIN_COS, incident_angle, laser_fit


def test_incident_angle_on_flat_ground() -> None:
    points = np.array([[0, 0, -2, 0, 0], [2, 0, -2, 0, 0], [5, 0, 0, 0, 0]], dtype=np.float32)
    theta = incident_angle(points, ranges(points))
    np.testing.assert_allclose(theta, [0.0, np.pi / 4, np.pi / 2], atol=1e-7)  # down, 45 deg, level


def test_laser_fit_recovers_an_exact_line_and_guards_level_points() -> None:
    r_xy = np.linspace(3.0, 50.0, 30)
    points = np.stack([r_xy, np.zeros(30), np.full(30, -1.8), np.zeros(30), np.zeros(30)], axis=1)
    r = ranges(points)
    intensity = (0.5 - 0.004 * r) * 1.8 / r  # I / cos(theta) = 0.5 - 0.004 r
    fit = laser_fit(points, r, intensity)
    np.testing.assert_allclose(fit.line, 0.5 - 0.004 * r, rtol=1e-9)
    np.testing.assert_allclose(fit.cos_theta, 1.8 / r, rtol=1e-9)
    level_points = np.array([[4.0, 0, 0, 0, 0], [5.0, 0, 0, 0, 0], [6.0, 0, -1, 0, 0]])
    level = laser_fit(level_points, ranges(level_points), np.array([0.1, 0.1, 0.1]))
    assert level.cos_theta[0] == pytest.approx(MIN_COS) and np.all(np.isfinite(level.line))
