"""Stage `calibrate`: per keyframe, the geometry every later stage needs, as plain arrays.

For each keyframe: `cam_from_lidar` (V, 4, 4), intrinsics (V, 3, 3) and lens distortion (V, 5) of its V
cameras (zeros for a pinhole camera), their image sizes (V, 2) as (W, H), `global_from_lidar` (4, 4), and
its sweeps' `lidar_from_sweep` (K, 4, 4) and time lags. (The temporal neighbours are the stage `neighbours`, `neighbours.py`.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.records import KeyframeRecord
from superflow.pipeline.base.projection import CameraGeometry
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
    distortion: np.ndarray  # (V, 5) float64, (k1, k2, p1, p2, k3); zeros for a pinhole camera

    def cameras(self) -> list[CameraGeometry]:
        """The cameras as projection inputs, in order."""
        return [
            CameraGeometry(self.cam_from_lidar[c], self.intrinsics[c], int(self.image_size[c, 0]), int(self.image_size[c, 1]),
                           distortion=self.distortion[c])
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
        distortion=np.array([np.zeros(5) if c.distortion is None else np.asarray(c.distortion, np.float64).reshape(5)
                             for c in cams], dtype=np.float64).reshape(-1, 5),
    )


@dataclass(frozen=True)
class CalibrateSettings:
    """cameras: the camera channels in shard order (`dataset.cameras`)."""

    cameras: tuple[str, ...]


def calibrate_sample(record: KeyframeRecord, settings: CalibrateSettings) -> Calibration:
    """Stage `calibrate`: the keyframe's geometry, cameras in shard order."""
    return calibrate(record, settings.cameras)
