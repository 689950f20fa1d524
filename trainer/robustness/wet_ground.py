"""Wet ground (Robo3D's rain/wet-ground corruption), implemented from the physics.

A water film on the road turns part of its diffuse return into a specular reflection away from the
sensor. On the ground-class points (``context.ground_ids``; a scan with fewer than
``context.min_ground_points`` of them is left unchanged), with intensity on a 0..1 scale:

1. Incident angle on flat ground: theta = arccos(-z / |p|).
2. Laser power: a least-squares line of I / cos(theta) against range, times 15 (power factor), is the
   emitted power P(r); the noise threshold is noise_floor times the line itself.
3. Reflectivity rho = I / cos(theta) / P, clipped to [0.05, 1].
4. Water transmittance t = max(t_p, t_s), the Fresnel power transmittances of the two passes
   air -> water and water -> air (n_air = 1.0003, n_water = 1.33).
5. Blend f = clip(water_height / 0.0012, 0, 1), tw = (1 - f) rho + f t / theta; the new intensity is
   clip(P cos(theta) tw, 0, I): water never brightens a point.
6. Ground points whose new intensity is at or below threshold * cos(theta) are removed with their labels.

Unlike Robo3D, which writes the non-ground points first, the output keeps the input order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import (
    INTENSITY, INTENSITY_FULL_SCALE, Z, Corrupted, CorruptionError, ScanContext, check_points, ground_mask, ranges,
)

N_AIR, N_WATER = 1.0003, 1.33
POWER_FACTOR = 15.0
FULL_WATER_M = 0.0012
MIN_REFLECTIVITY = 0.05


def fresnel_transmittance(theta: NDArray[np.float64], n1: float, n2: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(T_s, T_p) power transmittance from index n1 into n2 at incidence theta (radians); 0 past the
    critical angle."""
    sin_t = n1 / n2 * np.sin(theta)
    total = sin_t >= 1.0
    cos_i, cos_t = np.cos(theta), np.sqrt(np.clip(1.0 - sin_t ** 2, 0.0, 1.0))
    r_s = ((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)) ** 2
    r_p = ((n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)) ** 2
    return np.where(total, 0.0, 1.0 - r_s), np.where(total, 0.0, 1.0 - r_p)


def water_transmittance(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """max(t_p, t_s) through the film: into the water at theta, back out at the refracted angle."""
    s_in, p_in = fresnel_transmittance(theta, N_AIR, N_WATER)
    inside = np.arcsin(np.clip(N_AIR / N_WATER * np.sin(theta), -1.0, 1.0))
    s_out, p_out = fresnel_transmittance(inside, N_WATER, N_AIR)
    return np.maximum(s_in * s_out, p_in * p_out)


def wet_ground(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
               water_height: float, noise_floor: float, context: ScanContext) -> Corrupted:
    """A water film ``water_height`` metres deep on the ground (see the module docstring); no randomness."""
    check_points(points, labels)
    if water_height < 0 or noise_floor < 0:
        raise CorruptionError(f"water_height and noise_floor must be >= 0; got {water_height}, {noise_floor}")
    n = points.shape[0]
    ground = np.flatnonzero(ground_mask(labels, context))
    out = points.astype(np.float64).copy()
    keep = np.ones(n, dtype=bool)
    if ground.size < max(context.min_ground_points, 2):
        return _result(points, labels, out, keep)
    r = ranges(points)[ground]
    intensity = out[ground, INTENSITY] / INTENSITY_FULL_SCALE
    theta = np.arccos(np.clip(-out[ground, Z] / np.maximum(r, 1e-9), -1.0, 1.0))
    cos_theta = np.maximum(np.cos(theta), 1e-6)
    slope, offset = np.polyfit(r, intensity / cos_theta, 1)
    line = slope * r + offset
    power = POWER_FACTOR * line
    rho = np.clip(intensity / cos_theta / np.where(power > 0, power, np.inf), MIN_REFLECTIVITY, 1.0)
    f = float(np.clip(water_height / FULL_WATER_M, 0.0, 1.0))
    tw = (1 - f) * rho + f * water_transmittance(theta) / np.maximum(theta, 1e-6)
    new = np.clip(power * cos_theta * tw, 0.0, intensity)
    out[ground, INTENSITY] = new * INTENSITY_FULL_SCALE
    keep[ground[new <= noise_floor * line * cos_theta]] = False
    return _result(points, labels, out, keep)


def _result(points: NDArray[np.float32], labels: NDArray[np.uint8], out: NDArray[np.float64],
            keep: NDArray[np.bool_]) -> Corrupted:
    index = np.flatnonzero(keep)
    return Corrupted(points=np.ascontiguousarray(out[index], dtype=np.float32),
                     labels=np.asarray(labels[index], dtype=np.uint8), source=index, moved=np.zeros(index.size, dtype=bool))
