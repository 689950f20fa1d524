"""Fog (Hahner et al., ICCV 2021, as nuScenes-C uses it), implemented from the physics.

The LiDAR pulse is P_0 sin^2(pi t / (2 tau_h)) for 0 <= t <= 2 tau_h. A hard target at range r returns
attenuated power: I <- round(exp(-2 alpha r) I). Fog in front of the target (a soft target with
backscatter beta) returns, at range R,

    P_soft(R) = C_A P_0 beta  int_0^{2 tau_h} sin^2(pi t / 2 tau_h) exp(-2 alpha s) xi(s) / s^2
                               H(r_0 - s) dt,          s = R - c t / 2,

where xi is the transmitter/receiver overlap (0 below r_1 = 0.9 m, linear up to r_2 = 1 m, then 1)
and H the step that keeps only fog in front of the target at r_0. For each r_0 in 0..200 m (0.1 m
steps) `fog_table` takes the argmax over R (`fog_distance`) and the maximum divided by C_A P_0 beta
(`fog_integral`, in seconds: t is in seconds, c = 299,792,458 m/s; the trapezoid rule over the
fog's range, see `fog_table`). A point is then replaced by its fog return when that is the
stronger echo: resp = fog_integral * I * r^2 * beta / beta_0 (beta_0 = gamma / pi, gamma = 1e-6; the
hard target's C_A P_0 = I r^2 / beta_0), and if resp > the attenuated I the point moves along its
ray to (fog_distance - c tau_h / 2) * r / d, d ~ U[r - 10, r + 10] (noise 10 m), takes intensity
resp (clipped to 255) and the ignore label. No point is added or removed. alpha is drawn per scan from
{0, 0.005, 0.01, 0.02, 0.03, 0.06}.

Our choices where the description leaves it open. A hard target's echo sin^2(pi (R - r_0) / (c tau_h))
peaks at R = r_0 + c tau_h / 2, and the sensor reports r_0, so the argmax R of the fog profile is
reported c tau_h / 2 = 3 m nearer (`MEASURED_OFFSET`): the same timing calibration for both echoes
(without it every fog return would sit ~3 m farther than the fog that makes it). d is clipped to at least r / 2, so a point nearer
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
S_STEP = 0.02
DISTANCE_NOISE = 10.0
MEASURED_OFFSET = C * TAU_H / 2


def overlap(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """xi(s): 0 below r_1, linear from r_1 to r_2, 1 beyond."""
    return np.clip((s - R_1) / (R_2 - R_1), 0.0, 1.0)


def fog_table(alpha: float) -> dict[str, NDArray[np.float64]]:
    """(fog_distance, fog_integral) for r_0 = 0, 0.1, ..., 200 m (2001 rows); see the module docstring.

    The integral is taken in the fog's range s = R - c t / 2 (dt = 2 ds / c), on nodes s_j = R - j h
    (h = `S_STEP`) with the trapezoid rule; the step H(r_0 - s) cuts it at s = r_0, inside a segment in
    general, so the cut segment counts in proportion. (Simpson's rule over t with H inside the
    integrand, as the reference code does, is biased at that cut: its alternating weights make the
    profile jump with R by several per cent.)
    """
    nodes = int(round(C * TAU_H / S_STEP))
    j = np.arange(nodes + 1)
    r_grid = np.arange(0.0, R0_MAX + C * TAU_H + R_STEP, R_STEP)
    s = r_grid[:, None] - j[None, :] * S_STEP
    pulse = np.sin(np.pi * j * S_STEP / (C * TAU_H)) ** 2  # sin^2(pi t / 2 tau_h) at t = 2 j h / c
    g = np.where(s > R_1, pulse * np.exp(-2 * alpha * s) * overlap(s) / np.maximum(s, R_1) ** 2, 0.0)
    segment = (g[:, :-1] + g[:, 1:]) / 2 * (2 * S_STEP / C)  # between s_j and s_{j+1}
    suffix = np.concatenate([np.cumsum(segment[:, ::-1], axis=1)[:, ::-1], np.zeros((r_grid.size, 1))], axis=1)
    r0 = np.round(np.arange(0.0, R0_MAX + R0_STEP / 2, R0_STEP), 1)
    # Without the cut the profile peaks at R*; for r_0 >= R* the cut only lowers ranges beyond r_0 >= R*,
    # so the answer is (R*, P(R*)) for every such r_0 and only the nearer targets need the loop.
    free = int(np.argmax(suffix[:, 0]))
    distance = np.full(r0.size, r_grid[free])
    integral = np.full(r0.size, suffix[free, 0])
    rows = np.arange(r_grid.size)
    for k in np.flatnonzero(r0 < r_grid[free]):
        limit = r0[k]
        cut = np.clip((r_grid - limit) / S_STEP, 0.0, float(nodes))
        whole = np.minimum(np.ceil(cut - 1e-12).astype(np.int64), nodes)
        part = np.maximum(whole - 1, 0)
        profile = suffix[rows, whole] + np.where(whole > 0, (whole - cut) * segment[rows, part], 0.0)
        best = int(np.argmax(profile))
        distance[k], integral[k] = r_grid[best], profile[best]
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
