"""Fog (Hahner et al., ICCV 2021, as nuScenes-C uses it), implemented from the physics.

The LiDAR pulse is P_0 sin^2(pi t / (2 tau_h)) for 0 <= t <= 2 tau_h. A hard target at range r returns
attenuated power: I <- round(exp(-2 alpha r) I). Fog in front of the target (a soft target with
backscatter beta) returns, at range R,

    P_soft(R) = C_A P_0 beta  int_0^{2 tau_h} sin^2(pi t / 2 tau_h) exp(-2 alpha s) xi(s) / s^2
                               H(r_0 - s) dt,          s = R - c t / 2,

for R <= r_0, and nothing past the target (P_soft(R) = 0 for R > r_0). xi is the transmitter/receiver
overlap (0 below r_1 = 0.9 m, linear up to r_2 = 1 m, then 1) and H the step that keeps only fog in
front of the target at r_0 (for R <= r_0 every s <= R lies in front, so H is 1 there). For each r_0
in 0..200 m (0.1 m steps) `fog_table` takes the argmax over R <= r_0 (`fog_distance`) and the maximum
divided by C_A P_0 beta (`fog_integral`, in seconds: t is in seconds, c = 299,792,458 m/s).

A point is replaced by its fog return when that is the stronger echo: resp = fog_integral * I * r^2 *
beta / beta_0 (beta_0 = gamma / pi, gamma = 1e-6; the hard target's C_A P_0 = I r^2 / beta_0), and if
resp > the attenuated I the point moves along its ray to fog_distance times the noise factor r / d,
d ~ U[r - 10, r + 10] (noise 10 m), takes intensity resp (not clipped to 255) and the ignore label.
No point is added or removed. alpha is drawn per scan from {0, 0.005, 0.01, 0.02, 0.03, 0.06}.

A point nearer than 10 m has d near 0 or below with some chance: its fog return lands far away, or
behind the sensor (r / d < 0), as in Robo3D. Our one guard: the new range is capped at
`MAX_FOG_RANGE` (200 m, the table's reach) on either side, since d -> 0 would throw the point to
infinity (Robo3D's lands kilometres away, past any voxel grid: ours would refuse such a scan). The
switch ``keep_in_front=True`` restores our earlier rule: d clipped to at least r / 2, so every fog return
stays in front of the sensor within 2 fog_distance (physically, fog cannot echo from behind).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import (
    INTENSITY, Corrupted, CorruptionError, ScanContext, check_points, ranges, unchanged_rows,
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
MAX_FOG_RANGE = R0_MAX


def overlap(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """xi(s): 0 below r_1, linear from r_1 to r_2, 1 beyond."""
    return np.clip((s - R_1) / (R_2 - R_1), 0.0, 1.0)


def soft_profile(r_grid: NDArray[np.float64], alpha: float) -> NDArray[np.float64]:
    """P_soft(R) / (C_A P_0 beta) at ranges ``r_grid`` with no target behind (H = 1), in seconds.

    Integrated in the fog's range s = R - c t / 2 (dt = 2 ds / c) by the trapezoid rule on the nodes
    s_j = R - j h, h = `S_STEP`, j = 0..c tau_h / h.
    """
    j = np.arange(int(round(C * TAU_H / S_STEP)) + 1)
    s = r_grid[:, None] - j[None, :] * S_STEP
    pulse = np.sin(np.pi * j * S_STEP / (C * TAU_H)) ** 2  # sin^2(pi t / 2 tau_h) at t = 2 j h / c
    g = np.where(s > R_1, pulse * np.exp(-2 * alpha * s) * overlap(s) / np.maximum(s, R_1) ** 2, 0.0)
    return np.sum((g[:, :-1] + g[:, 1:]) / 2, axis=1) * (2 * S_STEP / C)


def fog_table(alpha: float) -> dict[str, NDArray[np.float64]]:
    """(fog_distance, fog_integral) for r_0 = 0, 0.1, ..., 200 m (2001 rows); see the module docstring.

    The profile is zero past the target and H(r_0 - s) = 1 before it, so row r_0 is the first argmax
    of `soft_profile` over R <= r_0: a running maximum along the range grid (`R_STEP`).
    """
    r_grid = np.arange(0.0, R0_MAX + R_STEP / 2, R_STEP)
    profile = soft_profile(r_grid, alpha)
    running = np.maximum.accumulate(profile)
    rises = profile > np.concatenate([[-np.inf], running[:-1]])  # a strictly new maximum: the first argmax
    argmax = np.maximum.accumulate(np.where(rises, np.arange(r_grid.size), 0))
    r0 = np.round(np.arange(0.0, R0_MAX + R0_STEP / 2, R0_STEP), 1)
    row = np.minimum(np.round(r0 / R_STEP).astype(np.int64), r_grid.size - 1)  # r_grid[row] == r0
    return {"r0": r0, "fog_distance": r_grid[argmax[row]], "fog_integral": running[row]}


def lookup(alpha: float) -> dict[str, NDArray[np.float64]]:
    """`fog_table` for ``alpha``, from the cache."""
    return cached_table(f"fog_integral_0m_to_200m_step0.1m_tau{TAU_H * 1e9:g}ns_alpha{alpha:g}",
                        lambda: fog_table(alpha))


def fog(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
        beta: float, context: ScanContext, keep_in_front: bool = False) -> Corrupted:
    """Fog of backscatter ``beta`` (see the module docstring; ``keep_in_front``: our divisor clip)."""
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
    new_range = table["fog_distance"][key[index]] * noise_factor(r[index], rng, keep_in_front=keep_in_front)
    new_range = np.clip(new_range, -MAX_FOG_RANGE, MAX_FOG_RANGE)
    out[index, :3] *= (new_range / r[index])[:, None]  # r > 0: a point at the sensor returns no fog
    out[index, INTENSITY] = response[index]
    return unchanged_rows(points, labels, out, scattered)


def noise_factor(r: NDArray[np.float64], rng: np.random.Generator, *, keep_in_front: bool) -> NDArray[np.float64]:
    """r / d with d ~ U[r - 10, r + 10] (+inf where d is exactly 0); d >= r / 2 with ``keep_in_front``."""
    d = rng.uniform(r - DISTANCE_NOISE, r + DISTANCE_NOISE)
    if keep_in_front:
        d = np.maximum(d, r / 2)
    return np.divide(r, d, out=np.full_like(r, np.inf), where=d != 0)
