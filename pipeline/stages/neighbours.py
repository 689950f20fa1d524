"""Stage `neighbours`: per keyframe, its temporal neighbours: the keyframes of the same scene nearest
to t - dt and t + dt (dt = `calibrate.dt_s`, 0.5 s by default), when one lies within half a keyframe
interval of that time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.records import KeyframeRecord
from superflow.schemas.errors import ConfigError


def temporal_neighbours(timestamps_us: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """For every keyframe of one scene, the index of the keyframe nearest to t - dt and to t + dt.

    A neighbour counts only if it lies within half the scene's median keyframe interval of the asked
    time; otherwise the entry is -1 (at the scene's ends, or across a gap).

    Args:
        timestamps_us: (T,) int64 keyframe times of one scene, increasing.
        dt_s: the time span, seconds (> 0).

    Returns:
        prev (T,) int64 and next (T,) int64 indices into `timestamps_us`, -1 where absent.
    """
    if dt_s <= 0:
        raise ConfigError(f"calibrate.dt_s must be > 0 seconds, got {dt_s}")
    t = np.asarray(timestamps_us, dtype=np.int64)
    n = t.shape[0]
    if n < 2:
        return np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    tolerance = 0.5 * float(np.median(np.diff(t)))
    dt_us = dt_s * 1e6

    def nearest(targets: np.ndarray) -> np.ndarray:
        pos = np.clip(np.searchsorted(t, targets), 1, n - 1)
        left, right = t[pos - 1], t[pos]
        idx = np.where(np.abs(targets - left) <= np.abs(right - targets), pos - 1, pos)
        ok = np.abs(t[idx] - targets) <= tolerance
        return np.where(ok, idx, -1)

    prev, nxt = nearest(t - dt_us), nearest(t + dt_us)
    prev[prev == np.arange(n)] = -1
    nxt[nxt == np.arange(n)] = -1
    return prev, nxt


@dataclass(frozen=True)
class Neighbours:
    """A keyframe's temporal neighbours at t - dt and t + dt ("" where there is none)."""

    prev: str
    next: str


@dataclass(frozen=True)
class NeighbourSettings:
    """dt_s: the temporal span of the triplet (`calibrate.dt_s`)."""

    dt_s: float


def find_neighbours(samples: tuple[str, ...], record: Mapping[str, KeyframeRecord],
                    settings: NeighbourSettings) -> dict[str, Neighbours]:
    """Stage `neighbours`: per sample the tokens of the keyframes nearest to t - dt and t + dt.

    A stage of its own, so that changing `calibrate.dt_s` re-runs only this and `write`. A sample whose
    record could not be read is not among `samples` and is nobody's neighbour.
    """
    times = np.array([record[t].timestamp_us for t in samples], dtype=np.int64)
    prev, nxt = temporal_neighbours(times, float(settings.dt_s))
    return {token: Neighbours(samples[prev[i]] if prev[i] >= 0 else "", samples[nxt[i]] if nxt[i] >= 0 else "")
            for i, token in enumerate(samples)}
