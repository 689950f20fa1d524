"""Snow (after Hahner et al., CVPR 2022, as nuScenes-C uses it), implemented from the physics.

**Snowflakes.** A snowfall rate s (mm/h) with terminal velocity v (m/s) is a water-equivalent rain rate
``sqrt((s / (487 * 0.1 * 0.003 * v))^3)`` mm/h and fills a share ``s / (3.6e6 * 0.1 * v)`` of space.
For every laser channel (ring) `sample_snowflakes` throws darts in the channel's scan sheet, a disk of
R_0 = 80 m around the sensor: positions uniform in area, diameters from the Gunn-Marshall exponential
distribution (rate 25.5 * rain_rate^-0.48 per cm, diameters above 2 cm redrawn) until the disks cover
that share of the sheet; a disk that overlaps an earlier one is rejected (dart throwing). Seed 42,
channel k drawn from seed (42, k). The flakes are cached per (s, v, channels) (`cache.cached_table`).

**Per beam.** The beam of point i (its ring's sheet, azimuth phi_i, range R_i) has divergence 0.003 rad,
so at range r it is w(r) = 0.003 r wide. A flake of radius a whose centre lies at distance delta from
the beam axis covers the share ``ratio = |[delta - a, delta + a] & [-w/2, w/2]| / w`` of the beam (a
1-D cross-section of the sheet). Light reaching flake j (or the target) has passed the flakes before it
on the way out and back: transmission T_j = prod_{i < j} (1 - ratio_i)^2. The received-power profile
(0.1 m bins, to 120 m) is

    P(R) = sum_j T_j ratio_j rho_snow xi(r_j) / r_j^2 p(R - r_j)  +  T_target rho_i / R_i^2 p(R - R_i),

with the pulse p(x) = cos^2(pi x / (c tau_h)) for |x| <= c tau_h / 2 (tau_h = 10 ns, centred so a lone
target's peak is its own range), snowflakes 90% reflective (rho_snow = 0.9), the target's reflectivity
rho_i = I_i / 255 (our assumption: intensity is calibrated reflectance, nuScenes' 0..255 scale) and
xi the overlap function of `fog.overlap`. Only beams with a flake in front of their target change.

* Peak within 0.2 m of R_i: the point stays; its intensity becomes 255 R_i^2 P(R_i) (the reflectance
  the sensor now infers, clipped to 255).
* Otherwise the point moves along its ray to the peak, intensity 255 R^2 P(R) (clipped), ignore label.
* Removal (after all channels): the noise threshold noise_floor x line x cos(theta) of the ground-class
  points (`ground.laser_fit`, noise floor 0.7) is fitted by a 2nd-order polynomial in range and
  evaluated at every point's range; every point that was not moved and whose intensity (after the
  snow, whether or not a flake met its beam) is at or below that curve is lost, with its label. With
  fewer than ``context.min_ground_points`` ground points nothing is removed (there is no fit), and a
  ground all at one range (spanning under 1 m) fits a constant (our guards for degenerate scans).

Our other choices: every scan rotates each channel's flake pattern by a random azimuth (the scan's own
seed), so consecutive scans see independent snow (flakes fall 0.8 m between two 0.5 s keyframes);
flakes nearer than r_1 = 0.9 m are left out (the receiver does not see them).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from superflow.trainer.robustness.base import (
    IGNORE, INTENSITY, INTENSITY_FULL_SCALE, RING, X, Y, Corrupted, CorruptionError, ScanContext, check_points, ground_mask,
    ranges,
)
from superflow.trainer.robustness.cache import cached_table
from superflow.trainer.robustness.fog import C, R_1, overlap
from superflow.trainer.robustness.ground import laser_fit

SHEET_RADIUS = 80.0
SAMPLING_SEED = 42
DIAMETER_CAP_CM = 2.0
DIVERGENCE = 0.003
TAU_H = 10e-9
PULSE = C * TAU_H
BIN = 0.1
MAX_RANGE = 120.0
SNOW_REFLECTIVITY = 0.9
SAME_RANGE = 0.2
NOISE_FLOOR = 0.7
_PAD = 0.02  # rad: flakes near +-pi are repeated across the seam; wider than any flake's half-width
_PULSE_BINS = int(np.ceil(PULSE / BIN)) + 1


def rain_rate(snowfall: float, velocity: float) -> float:
    """Water-equivalent rain rate (mm/h) of snowfall ``snowfall`` mm/h at terminal velocity ``velocity``."""
    return float(np.sqrt((snowfall / (487 * 0.1 * 0.003 * velocity)) ** 3))


def occupancy(snowfall: float, velocity: float) -> float:
    """The share of space the snowflakes fill."""
    return snowfall / (3.6e6 * 0.1 * velocity)


def _channel_flakes(rng: np.random.Generator, rate: float, share: float) -> tuple[NDArray[np.float64], ...]:
    """(rho, psi, radius) in metres / radians of one channel's snowflakes, by dart throwing."""
    lam = 25.5 * rate ** -0.48  # per cm
    target = share * np.pi * SHEET_RADIUS ** 2
    diameters: list[NDArray[np.float64]] = []
    area = 0.0
    while area < target:
        draw = rng.exponential(1.0 / lam, 4096)
        draw = draw[draw <= DIAMETER_CAP_CM] / 100.0
        cumulative = area + np.cumsum(np.pi * draw ** 2 / 4)
        stop = int(np.searchsorted(cumulative, target)) + 1
        diameters.append(draw[:stop])
        area = float(cumulative[min(stop, draw.size) - 1])
    radius = np.concatenate(diameters) / 2
    rho = SHEET_RADIUS * np.sqrt(rng.random(radius.size))
    psi = rng.uniform(-np.pi, np.pi, radius.size)
    xy = np.stack([rho * np.cos(psi), rho * np.sin(psi)], axis=1)
    pairs = cKDTree(xy).query_pairs(2 * float(radius.max()), output_type="ndarray")
    if pairs.size:
        later = pairs.max(axis=1)
        hit = np.linalg.norm(xy[pairs[:, 0]] - xy[pairs[:, 1]], axis=1) < radius[pairs[:, 0]] + radius[pairs[:, 1]]
        rejected = np.unique(later[hit])
        keep = np.setdiff1d(np.arange(radius.size), rejected)
        rho, psi, radius = rho[keep], psi[keep], radius[keep]
    near = rho >= R_1
    return rho[near], psi[near], radius[near]


def sample_snowflakes(snowfall: float, velocity: float, channels: int) -> dict[str, NDArray[np.float64]]:
    """Every channel's flakes, sorted by (channel, azimuth), the seam at +-pi padded by `_PAD`.

    Returns arrays ``key`` (channel * 10 + psi, sorted), ``rho``, ``radius``, ``psi`` and ``half``, the
    azimuth half-width a beam can be hit within (the flake's angular radius plus half the divergence).
    """
    rate, share = rain_rate(snowfall, velocity), occupancy(snowfall, velocity)
    keys, rhos, radii, psis = [], [], [], []
    for k in range(channels):
        rho, psi, radius = _channel_flakes(np.random.default_rng([SAMPLING_SEED, k]), rate, share)
        low, high = psi < -np.pi + _PAD, psi > np.pi - _PAD
        psi = np.concatenate([psi[high] - 2 * np.pi, psi, psi[low] + 2 * np.pi])
        rho = np.concatenate([rho[high], rho, rho[low]])
        radius = np.concatenate([radius[high], radius, radius[low]])
        order = np.argsort(psi, kind="stable")
        keys.append(10.0 * k + psi[order])
        psis.append(psi[order])
        rhos.append(rho[order])
        radii.append(radius[order])
    rho_all, radius_all = np.concatenate(rhos), np.concatenate(radii)
    half = np.arcsin(np.minimum(radius_all / rho_all, 1.0)) + DIVERGENCE / 2
    return {"key": np.concatenate(keys), "rho": rho_all.astype(np.float32), "radius": radius_all.astype(np.float32),
            "psi": np.concatenate(psis), "half": half}


def snowflakes(snowfall: float, velocity: float, channels: int) -> dict[str, NDArray[np.float64]]:
    """`sample_snowflakes`, from the cache."""
    name = f"snowflakes_gunn_{snowfall:g}mmh_{velocity:g}ms_R{SHEET_RADIUS:g}m_seed{SAMPLING_SEED}_{channels}ch"
    return cached_table(name, lambda: sample_snowflakes(snowfall, velocity, channels))


def _occluders(points: NDArray[np.float32], r: NDArray[np.float64], channel: NDArray[np.int64],
               rotation: NDArray[np.float64], flakes: dict[str, NDArray[np.float64]]) -> tuple[NDArray[np.int64], ...]:
    """(point, flake range, ratio) of every flake in front of a point's target that its beam hits.

    Searched from the flakes' side: a flake spans ``half`` radians of azimuth (its own angular radius
    plus the beam's half-divergence), which holds at most a beam or two, so each flake costs two binary
    searches in the points sorted by (channel, azimuth).
    """
    phi = np.arctan2(points[:, Y], points[:, X]).astype(np.float64) - rotation[channel]
    phi = (phi + np.pi) % (2 * np.pi) - np.pi
    key = 10.0 * channel + phi
    by_key = np.argsort(key, kind="stable")
    sorted_key = key[by_key]
    lo = np.searchsorted(sorted_key, flakes["key"] - flakes["half"])
    hi = np.searchsorted(sorted_key, flakes["key"] + flakes["half"])
    counts = hi - lo
    flake = np.repeat(np.arange(counts.size), counts)
    point = by_key[np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(flake.size)]
    rho = flakes["rho"][flake].astype(np.float64)
    front = rho < r[point]
    point, flake, rho = point[front], flake[front], rho[front]
    delta = rho * np.sin(flakes["psi"][flake] - phi[point])
    a = flakes["radius"][flake].astype(np.float64)
    half = rho * DIVERGENCE / 2
    ratio = np.clip(np.minimum(delta + a, half) - np.maximum(delta - a, -half), 0.0, None) / (2 * half)
    hit = ratio > 0
    return point[hit], rho[hit], np.minimum(ratio[hit], 1.0)


def _transmission(point: NDArray[np.int64], rho: NDArray[np.float64], ratio: NDArray[np.float64],
                  n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two-way transmission to each occluder (pairs sorted by (point, rho)) and to each point's target."""
    log_pass = 2 * np.log(np.maximum(1.0 - ratio, 1e-12))
    total = np.bincount(point, weights=log_pass, minlength=n)
    inclusive = np.cumsum(log_pass)
    first = np.searchsorted(point, point)  # start of each pair's group
    before = inclusive - log_pass - (inclusive[first] - log_pass[first])
    return np.exp(before), np.exp(total)


def _profile_peaks(beam: NDArray[np.int64], centre: NDArray[np.float64], amplitude: NDArray[np.float64],
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """(beam, peak range, peak power) of the summed pulses ``amplitude * p(R - centre)`` per beam.

    A pulse that overlaps no other pulse of its beam peaks at its centre with its amplitude; where
    pulses overlap, their sum is evaluated on the 0.1 m bins they cover. Inputs sorted by (beam, centre).
    """
    same = beam[1:] == beam[:-1]
    close = same & (np.diff(centre) < PULSE)
    clustered = np.zeros(beam.size, dtype=bool)
    clustered[1:] |= close
    clustered[:-1] |= close
    lone = ~clustered
    cand_beam, cand_range, cand_power = [beam[lone]], [centre[lone]], [amplitude[lone]]
    if clustered.any():
        b, c, a = beam[clustered], centre[clustered], amplitude[clustered]
        bins = np.maximum(np.ceil((c - PULSE / 2) / BIN).astype(np.int64)[:, None] + np.arange(_PULSE_BINS), 0)
        value = a[:, None] * _pulse(bins * BIN - c[:, None])
        stride = int(MAX_RANGE / BIN) + 2 * _PULSE_BINS
        keys, inverse = np.unique((b[:, None] * stride + bins).ravel(), return_inverse=True)
        cand_beam.append(keys // stride)
        cand_range.append((keys % stride) * BIN)
        cand_power.append(np.bincount(inverse.ravel(), weights=value.ravel()))
    beams, at, power = np.concatenate(cand_beam), np.concatenate(cand_range), np.concatenate(cand_power)
    order = np.argsort(beams, kind="stable")
    beams, at, power = beams[order], at[order], power[order]
    starts = np.flatnonzero(np.concatenate([[True], beams[1:] != beams[:-1]]))
    best = np.maximum.reduceat(power, starts)
    group = np.repeat(np.arange(starts.size), np.diff(np.append(starts, beams.size)))
    hits = np.flatnonzero(power >= best[group])
    first = hits[np.searchsorted(group[hits], np.arange(starts.size))]
    return beams[first], at[first], power[first]


def noise_threshold(points: NDArray[np.float32], r: NDArray[np.float64], intensity: NDArray[np.float64],
                    ground: NDArray[np.bool_], context: ScanContext) -> NDArray[np.float64] | None:
    """(N,) the noise-threshold curve at every point's range (module docstring, Removal); None: too few
    ground points."""
    if int(ground.sum()) < max(context.min_ground_points, 3):
        return None
    fit = laser_fit(points[ground], r[ground], intensity[ground])
    degree = 2 if np.ptp(fit.r) >= 1.0 else 0
    return np.polyval(np.polyfit(fit.r, NOISE_FLOOR * fit.line * fit.cos_theta, degree), r)


def snow(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
         snowfall: float, velocity: float, context: ScanContext) -> Corrupted:
    """Snowfall of ``snowfall`` mm/h at terminal velocity ``velocity`` m/s (see the module docstring)."""
    check_points(points, labels)
    if snowfall <= 0 or velocity <= 0:
        raise CorruptionError(f"snowfall and terminal velocity must be positive; got {snowfall}, {velocity}")
    flakes = snowflakes(snowfall, velocity, context.num_rings)
    return scatter_in_snow(points, labels, flakes, rng.uniform(-np.pi, np.pi, context.num_rings), context)


def scatter_in_snow(points: NDArray[np.float32], labels: NDArray[np.uint8], flakes: dict[str, NDArray[np.float64]],
                    rotation: NDArray[np.float64], context: ScanContext) -> Corrupted:
    """The deterministic heart of `snow`: the scan seen through ``flakes`` (`sample_snowflakes`' layout),
    each channel's pattern turned by ``rotation[channel]`` radians, then the noise-threshold removal."""
    n = points.shape[0]
    r = ranges(points)
    intensity = points[:, INTENSITY].astype(np.float64)
    out, moved = _through_flakes(points, r, flakes, rotation, context)
    keep = np.ones(n, dtype=bool)
    threshold = noise_threshold(points, r, intensity, ground_mask(labels, context), context)
    if threshold is not None:
        keep &= moved | (out[:, INTENSITY] > threshold)
    index = np.flatnonzero(keep)
    new_labels = np.asarray(labels, dtype=np.uint8).copy()
    new_labels[moved] = IGNORE
    return Corrupted(points=np.ascontiguousarray(out[index], dtype=np.float32), labels=new_labels[index],
                     source=index, moved=moved[index])


def _through_flakes(points: NDArray[np.float32], r: NDArray[np.float64], flakes: dict[str, NDArray[np.float64]],
                    rotation: NDArray[np.float64], context: ScanContext) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(points after the snow as float64, moved mask): every beam's power profile and its peak."""
    n = points.shape[0]
    channel = np.clip(points[:, RING].astype(np.int64), 0, context.num_rings - 1)
    intensity = points[:, INTENSITY].astype(np.float64)
    out = points.astype(np.float64).copy()
    moved = np.zeros(n, dtype=bool)
    point, rho, ratio = _occluders(points, np.where(r <= MAX_RANGE, r, 0.0), channel, rotation, flakes)
    if point.size == 0:  # no beam meets a flake before its target
        return out, moved
    order = np.argsort(point * (2 * MAX_RANGE) + rho, kind="stable")  # by (point, rho): rho < MAX_RANGE
    point, rho, ratio = point[order], rho[order], ratio[order]
    to_flake, to_target = _transmission(point, rho, ratio, n)
    flake_power = to_flake * ratio * SNOW_REFLECTIVITY * overlap(rho) / rho ** 2
    affected = np.unique(point)
    target_power = to_target[affected] * (intensity[affected] / INTENSITY_FULL_SCALE) / np.maximum(r[affected], 1e-6) ** 2
    beam_all, centre_all = np.concatenate([point, affected]), np.concatenate([rho, r[affected]])
    order = np.argsort(beam_all * (2 * MAX_RANGE) + centre_all, kind="stable")
    beams, peak_range, peak_power = _profile_peaks(beam_all[order], centre_all[order],
                                                   np.concatenate([flake_power, target_power])[order])
    at_target = np.bincount(point, weights=flake_power * _pulse(r[point] - rho), minlength=n)[beams]
    at_target += to_target[beams] * intensity[beams] / INTENSITY_FULL_SCALE / np.maximum(r[beams], 1e-6) ** 2
    moved_beams = np.abs(peak_range - r[beams]) > SAME_RANGE
    stay = beams[~moved_beams]
    out[stay, INTENSITY] = np.minimum(INTENSITY_FULL_SCALE * r[stay] ** 2 * at_target[~moved_beams], INTENSITY_FULL_SCALE)
    go = beams[moved_beams]
    out[go, :3] *= (peak_range[moved_beams] / np.maximum(r[go], 1e-9))[:, None]
    out[go, INTENSITY] = np.minimum(INTENSITY_FULL_SCALE * peak_range[moved_beams] ** 2 * peak_power[moved_beams],
                                    INTENSITY_FULL_SCALE)
    moved[go] = True
    return out, moved


def _pulse(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """p(x) = cos^2(pi x / (c tau_h)) for |x| <= c tau_h / 2, else 0."""
    return np.where(np.abs(x) <= PULSE / 2, np.cos(np.pi * x / PULSE) ** 2, 0.0)
