"""Wet ground (Robo3D's rain/wet-ground corruption), implemented from the physics.

A water film on the road turns part of its diffuse return into a specular reflection away from the
sensor. On the ground-class points (``context.ground_ids``; a scan with fewer than
``context.min_ground_points`` of them is left unchanged), with intensity I on a 0..1 scale:

1. Incident angle theta and the laser line of `ground.laser_fit`: a least-squares line of
   I / cos(theta) against range; 15 x the line (power factor) is the emitted power P(r), and the noise
   threshold is noise_floor x the line itself.
2. Reflectivity rho = I / cos(theta) / P, and rho_c = clip(rho, 0.05, 1) where it enters the film.
3. Fresnel power coefficients (`fresnel_power`): (R_a, T_a) from air into water at theta, (R_w, T_w)
   from water back into air at the refracted angle theta' (n_air = 1.0003, n_water = 1.33).
4. The ground return through the film, per polarisation, the light that enters the water, is
   reflected by the ground (rho_c) and leaves, summed over its bounces between ground and surface:
   t = T_a rho_c T_w / (1 - rho_c R_w); then t = max(t_p, t_s) (`film_return`).
5. Blend f = clip(water_height / 0.0012, 0, 1), tw = (1 - f) rho + f t / theta with the *unclipped*
   rho; the new intensity is clip(P cos(theta) tw, 0, I): water never brightens a point.
6. Ground points whose new intensity is at or below threshold * cos(theta) are removed with their labels.

Step 5 is evaluated as (1 - f) I + f P cos(theta) t / theta, the same number ((1 - f) rho P cos(theta)
is (1 - f) I), so a fitted power at or below zero (the line can cross zero far out) divides by nothing;
there rho_c is 0.05, as the clip gives a negative rho.

Unlike Robo3D, which writes the non-ground points first, the output keeps the input order (no score
depends on the order; ``Corrupted.source`` stays increasing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import (
    INTENSITY, INTENSITY_FULL_SCALE, Corrupted, CorruptionError, ScanContext, check_points, ground_mask, ranges,
)
from superflow.trainer.robustness.ground import laser_fit

N_AIR, N_WATER = 1.0003, 1.33
POWER_FACTOR = 15.0
FULL_WATER_M = 0.0012
MIN_REFLECTIVITY = 0.05


@dataclass(frozen=True, eq=False)
class FresnelPower:
    """Power reflectance R and transmittance T of the s and p polarisations, arrays like theta."""

    r_s: NDArray[np.float64]
    t_s: NDArray[np.float64]
    r_p: NDArray[np.float64]
    t_p: NDArray[np.float64]


def refracted_angle(theta: NDArray[np.float64], n_in: float, n_out: float) -> NDArray[np.float64]:
    """Snell's law: theta' with n_in sin(theta) = n_out sin(theta') (sin theta' clipped to [-1, 1])."""
    return np.arcsin(np.clip(n_in / n_out * np.sin(theta), -1.0, 1.0))


def fresnel_power(theta: NDArray[np.float64], n_in: float, n_out: float) -> FresnelPower:
    """Power coefficients at incidence ``theta`` (radians) from index ``n_in`` into ``n_out``.

    From the amplitudes r_s = (n_i c_i - n_o c_o) / (n_i c_i + n_o c_o), t_s = 2 n_i c_i / (n_i c_i +
    n_o c_o), r_p = (n_o c_i - n_i c_o) / (n_o c_i + n_i c_o), t_p = 2 n_i c_i / (n_o c_i + n_i c_o)
    (c_i = cos theta, c_o = cos theta'): R = r^2, T = t^2 n_o c_o / (n_i c_i), written as
    4 n_i n_o c_i c_o / (denominator)^2 so that grazing incidence (c_i = 0) gives T = 0, not 0 / 0.
    """
    theta = np.asarray(theta, dtype=np.float64)
    c_i, c_o = np.cos(theta), np.cos(refracted_angle(theta, n_in, n_out))
    den_s, den_p = n_in * c_i + n_out * c_o, n_out * c_i + n_in * c_o
    cross = 4 * n_in * n_out * c_i * c_o
    return FresnelPower(r_s=((n_in * c_i - n_out * c_o) / den_s) ** 2, t_s=cross / den_s ** 2,
                        r_p=((n_out * c_i - n_in * c_o) / den_p) ** 2, t_p=cross / den_p ** 2)


def film_return(theta: NDArray[np.float64], rho_c: NDArray[np.float64]) -> NDArray[np.float64]:
    """t = max over polarisations of T_a rho_c T_w / (1 - rho_c R_w) (the module docstring, step 4)."""
    into = fresnel_power(theta, N_AIR, N_WATER)
    out = fresnel_power(refracted_angle(theta, N_AIR, N_WATER), N_WATER, N_AIR)
    t_s = into.t_s * rho_c * out.t_s / (1.0 - rho_c * out.r_s)
    t_p = into.t_p * rho_c * out.t_p / (1.0 - rho_c * out.r_p)
    return np.maximum(t_p, t_s)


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
        return _result(labels, out, keep)
    intensity = out[ground, INTENSITY] / INTENSITY_FULL_SCALE
    fit = laser_fit(points[ground], ranges(points)[ground], intensity)
    power = POWER_FACTOR * fit.line
    rho = np.divide(intensity / fit.cos_theta, power, out=np.zeros_like(power), where=power > 0)
    rho_c = np.clip(rho, MIN_REFLECTIVITY, 1.0)
    f = float(np.clip(water_height / FULL_WATER_M, 0.0, 1.0))
    through_film = power * fit.cos_theta * film_return(fit.theta, rho_c) / np.maximum(fit.theta, 1e-6)
    new = np.clip((1 - f) * intensity + f * through_film, 0.0, intensity)
    out[ground, INTENSITY] = new * INTENSITY_FULL_SCALE
    keep[ground[new <= noise_floor * fit.line * fit.cos_theta]] = False
    return _result(labels, out, keep)


def _result(labels: NDArray[np.uint8], out: NDArray[np.float64], keep: NDArray[np.bool_]) -> Corrupted:
    index = np.flatnonzero(keep)
    return Corrupted(points=np.ascontiguousarray(out[index], dtype=np.float32),
                     labels=np.asarray(labels[index], dtype=np.uint8), source=index,
                     moved=np.zeros(index.size, dtype=bool))
