"""Fog (Hahner et al., ICCV 2021, as nuScenes-C uses it), implemented from the physics.

The LiDAR pulse is P_0 sin^2(pi t / (2 tau_h)) for 0 <= t <= 2 tau_h. A hard target at range r returns
attenuated power: I <- round(exp(-2 alpha r) I). Fog in front of the target (a soft target with
backscatter beta) returns, at range R,

    P_soft(R) = C_A P_0 beta  int_0^{2 tau_h} sin^2(pi t / 2 tau_h) exp(-2 alpha s) xi(s) / s^2
                               H(r_0 - s) dt,          s = R - c t / 2,

where xi is the transmitter/receiver overlap (0 below r_1 = 0.9 m, linear up to r_2 = 1 m, then 1)
and H the step that keeps only fog in front of the target at r_0. For each r_0 in 0..200 m (0.1 m
steps) `fog_table` takes the argmax over R (`fog_distance`) and the maximum divided by C_A P_0 beta
(`fog_integral`, Simpson's rule over t). A point is then replaced by its fog return when that is the
stronger echo: resp = fog_integral * I * r^2 * beta / beta_0 (beta_0 = gamma / pi, gamma = 1e-6; the
hard target's C_A P_0 = I r^2 / beta_0), and if resp > the attenuated I the point moves along its
ray to (fog_distance - c tau_h / 2) * r / d, d ~ U[r - 10, r + 10] (noise 10 m), takes intensity
resp (clipped to 255) and the ignore label. No point is added or removed. alpha is drawn per scan from
{0, 0.005, 0.01, 0.02, 0.03, 0.06}.

Our choices where the description leaves it open. A hard target's echo sin^2(pi (R - r_0) / (c tau_h))
peaks at R = r_0 + c tau_h / 2, and the sensor reports r_0, so the argmax R of the fog profile is
reported c tau_h / 2 = 3 m nearer (`MEASURED_OFFSET`): the same timing calibration for both echoes,
and the fog return never lands behind its target. d is clipped to at least r / 2, so a point nearer
than 20 m cannot be thrown behind the sensor or to infinity (at most twice fog_distance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import (
    INTENSITY, INTENSITY_FULL_SCALE, Corrupted, CorruptionError, ScanContext, check_points, ranges, unchanged_rows,
)
from superflow.trainer.robustness.cache import cached_table

ALPHAS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.06)
GAMMA = 1e-6
BETA_0 = GAMMA / np.pi
TAU_H = 20e-9
R_1, R_2 = 0.9, 1.0
C = 299_792_458.0
R0_MAX, R0_STEP = 200.0, 0.1
R_STEP = 0.02
SIMPSON_INTERVALS = 100
DISTANCE_NOISE = 10.0
MEASURED_OFFSET = C * TAU_H / 2


def overlap(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """xi(s): 0 below r_1, linear from r_1 to r_2, 1 beyond."""
    return np.clip((s - R_1) / (R_2 - R_1), 0.0, 1.0)


def _simpson_weights(n: int, h: float) -> NDArray[np.float64]:
    w = np.ones(n + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return w * h / 3.0


def fog_table(alpha: float) -> dict[str, NDArray[np.float64]]:
    """(fog_distance, fog_integral) for r_0 = 0, 0.1, ..., 200 m (2001 rows); see the module docstring.

    For each R (R_STEP grid) and Simpson node t_k the integrand is g[R, k]; the step H(r_0 - s) keeps the
    nodes with s = R - c t_k / 2 <= r_0, i.e. k >= k_0(R, r_0), so P(R; r_0) is a suffix sum of g.
    """
    t = np.linspace(0.0, 2 * TAU_H, SIMPSON_INTERVALS + 1)
    weights = _simpson_weights(SIMPSON_INTERVALS, t[1] - t[0]) * np.sin(np.pi * t / (2 * TAU_H)) ** 2
    r_grid = np.arange(0.0, R0_MAX + C * TAU_H + R_STEP, R_STEP)
    s = r_grid[:, None] - C * t[None, :] / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(s > R_1, weights * np.exp(-2 * alpha * s) * overlap(s) / np.maximum(s, R_1) ** 2, 0.0)
    suffix = np.concatenate([np.cumsum(g[:, ::-1], axis=1)[:, ::-1], np.zeros((g.shape[0], 1))], axis=1)
    r0 = np.round(np.arange(0.0, R0_MAX + R0_STEP / 2, R0_STEP), 1)
    node_step = C * (t[1] - t[0]) / 2
    distance = np.zeros(r0.size)
    integral = np.zeros(r0.size)
    rows = np.arange(r_grid.size)
    for j, limit in enumerate(r0):
        k0 = np.clip(np.ceil((r_grid - limit) / node_step - 1e-9), 0, SIMPSON_INTERVALS + 1).astype(np.int64)
        profile = suffix[rows, k0]
        best = int(np.argmax(profile))
        distance[j], integral[j] = r_grid[best], profile[best]
    return {"r0": r0, "fog_distance": distance, "fog_integral": integral}


def lookup(alpha: float) -> dict[str, NDArray[np.float64]]:
    """`fog_table` for ``alpha``, from the cache."""
    return cached_table(f"fog_integral_0m_to_200m_step0.1m_tau{TAU_H * 1e9:g}ns_alpha{alpha:g}",
                        lambda: fog_table(alpha))


def fog(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
        beta: float, context: ScanContext) -> Corrupted:
    """Fog of backscatter ``beta`` (see the module docstring)."""
    check_points(points, labels)
    if beta <= 0:
        raise CorruptionError(f"fog beta must be positive; got {beta}")
    alpha = float(rng.choice(ALPHAS))
    table = lookup(alpha)
    r = ranges(points)
    intensity = points[:, INTENSITY].astype(np.float64)
    attenuated = np.round(np.exp(-2 * alpha * r) * intensity)
    key = np.minimum(np.round(r / R0_STEP).astype(np.int64), table["r0"].size - 1)
    response = table["fog_integral"][key] * intensity * r ** 2 * beta / BETA_0
    scattered = response > attenuated
    out = points.astype(np.float64).copy()
    out[:, INTENSITY] = attenuated
    index = np.flatnonzero(scattered)
    d = rng.uniform(r[index] - DISTANCE_NOISE, r[index] + DISTANCE_NOISE)
    d = np.maximum(d, r[index] / 2)
    new_range = np.maximum(table["fog_distance"][key[index]] - MEASURED_OFFSET, 0.0) * r[index] / d
    out[index, :3] *= (new_range / np.maximum(r[index], 1e-9))[:, None]
    out[index, INTENSITY] = np.minimum(response[index], INTENSITY_FULL_SCALE)
    return unchanged_rows(points, labels, out, scattered)
