"""The laser fit on the ground classes that wet ground and snow share (Robo3D's flat-earth model).

On the ground-class points, with intensity I on any linear scale:

1. Incident angle on flat ground: theta = arccos(-z / |p|).
2. A least-squares line of I / cos(theta) against range r: ``line(r) = slope r + offset``. Wet ground
   takes 15 x the line as the laser's emitted power; both corruptions take ``noise_floor x line x
   cos(theta)`` as the intensity at or below which a return is lost in the noise.

cos(theta) is kept at or above 1e-6: a ground point level with or above the sensor (a road up a hill)
would otherwise divide by zero or turn the intensity negative (our guard; on nuScenes the ground lies
~1.8 m below the sensor, so it does not bite there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import Z

MIN_COS = 1e-6


@dataclass(frozen=True, eq=False)
class LaserFit:
    """The ground fit of one scan.

    Attributes:
        r: (G,) float64 ranges of the ground points.
        theta: (G,) float64 incident angles (radians).
        cos_theta: (G,) float64 cos(theta), at least `MIN_COS`.
        line: (G,) float64 the fitted I / cos(theta) at each ground point's range.
    """

    r: NDArray[np.float64]
    theta: NDArray[np.float64]
    cos_theta: NDArray[np.float64]
    line: NDArray[np.float64]


def incident_angle(points: NDArray[np.floating], r: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) theta = arccos(-z / |p|) of ``points`` at ranges ``r``: 0 straight down, pi/2 grazing."""
    return np.arccos(np.clip(-points[:, Z].astype(np.float64) / np.maximum(r, 1e-9), -1.0, 1.0))


def laser_fit(points: NDArray[np.floating], r: NDArray[np.float64], intensity: NDArray[np.float64]) -> LaserFit:
    """The fit over ``points`` (the ground points only, at least 2), their ranges and intensities."""
    theta = incident_angle(points, r)
    cos_theta = np.maximum(np.cos(theta), MIN_COS)
    slope, offset = np.polyfit(r, intensity / cos_theta, 1)
    return LaserFit(r=r, theta=theta, cos_theta=cos_theta, line=slope * r + offset)
