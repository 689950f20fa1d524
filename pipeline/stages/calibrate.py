"""Stage `calibrate`: per keyframe, the geometry every later stage needs, as plain arrays.

For each keyframe: `cam_from_lidar` (V, 4, 4) and intrinsics (V, 3, 3) of its V cameras, their image
sizes (V, 2) as (W, H), `global_from_lidar` (4, 4), its sweeps' `lidar_from_sweep` (K, 4, 4) and time
lags, and its temporal neighbours: the keyframes of the same scene nearest to t - dt and t + dt
(dt = 0.5 s by default), when one lies within half a keyframe interval of that time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.records import KeyframeRecord
from superflow.pipeline.stages.project import CameraGeometry
from superflow.schemas.errors import ConfigError


@dataclass(frozen=True)
class Calibration:
    """The geometry of one keyframe (see the module docstring for frames and shapes)."""

    cam_from_lidar: np.ndarray  # (V, 4, 4) float64
    intrinsics: np.ndarray  # (V, 3, 3) float64
    image_size: np.ndarray  # (V, 2) int32, (W, H)
    global_from_lidar: np.ndarray  # (4, 4) float64
    lidar_from_sweep: np.ndarray  # (K, 4, 4) float64
    sweep_time_lag_s: np.ndarray  # (K,) float64

    def cameras(self) -> list[CameraGeometry]:
        """The cameras as projection inputs, in order."""
        return [
            CameraGeometry(self.cam_from_lidar[c], self.intrinsics[c], int(self.image_size[c, 0]), int(self.image_size[c, 1]))
            for c in range(self.cam_from_lidar.shape[0])
        ]


def calibrate(record: KeyframeRecord, channels: Sequence[str]) -> Calibration:
    """Gather a keyframe's geometry in a fixed camera order.

    Args:
        record: the keyframe, as the dataset adapter gives it.
        channels: the camera channels in the order the shards use.

    Raises:
        ConfigError: the keyframe lacks one of the asked-for channels.
    """
    by_channel = {c.channel: c for c in record.cameras}
    missing = [c for c in channels if c not in by_channel]
    if missing:
        raise ConfigError(f"keyframe {record.sample_token} has no camera {missing}; it has {sorted(by_channel)}")
    cams = [by_channel[c] for c in channels]
    return Calibration(
        cam_from_lidar=np.stack([c.cam_from_lidar for c in cams]).astype(np.float64),
        intrinsics=np.stack([c.intrinsics for c in cams]).astype(np.float64),
        image_size=np.array([[c.width, c.height] for c in cams], dtype=np.int32).reshape(-1, 2),
        global_from_lidar=np.asarray(record.global_from_lidar, dtype=np.float64),
        lidar_from_sweep=np.stack([s.lidar_from_sweep for s in record.sweeps]).astype(np.float64)
        if record.sweeps else np.zeros((0, 4, 4), np.float64),
        sweep_time_lag_s=np.array([s.time_lag_s for s in record.sweeps], dtype=np.float64),
    )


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
class CalibrateSettings:
    """cameras: the camera channels in shard order (`dataset.cameras`)."""

    cameras: tuple[str, ...]


def calibrate_sample(record: KeyframeRecord, settings: CalibrateSettings) -> Calibration:
    """Stage `calibrate`: the keyframe's geometry, cameras in shard order."""
    return calibrate(record, settings.cameras)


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
