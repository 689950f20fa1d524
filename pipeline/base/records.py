"""The typed records and arrays a dataset adapter yields. Nothing downstream of an adapter knows a dataset's layout.

Conventions (see also `superflow.pipeline.base.geometry`):
- Rigid transforms are named `target_from_source`, 4x4 float64, composed with `@`.
- Points are (N, C) arrays. Times are integer microseconds (`*_us`) or float seconds (`*_s`).
- Paths are absolute and have been checked to lie inside the dataroot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class CameraFrame:
    """One camera image belonging to a keyframe.

    `cam_from_lidar` maps points in the keyframe's LiDAR frame (at the LiDAR timestamp) into this
    camera's frame at the camera's own timestamp: camera <- ego(cam time) <- global <- ego(lidar time)
    <- lidar. `intrinsics` is the 3x3 pinhole matrix K, so pixel = K @ p_cam / p_cam[2]; a camera with
    lens distortion (Waymo's) also gives `distortion` (k1, k2, p1, p2, k3), applied to the normalised
    coordinates before K (`superflow.pipeline.base.geometry.distort`); None for a pinhole camera.
    """

    channel: str
    sample_data_token: str
    image_path: Path
    width: int
    height: int
    timestamp_us: int
    intrinsics: np.ndarray  # (3, 3) float64
    cam_from_lidar: np.ndarray  # (4, 4) float64
    distortion: np.ndarray | None = None  # (5,) float64, or None (pinhole)


@dataclass(frozen=True)
class SweepFrame:
    """A LiDAR sweep before the keyframe, with the transform that motion-compensates it.

    `lidar_from_sweep` maps points in the sweep's LiDAR frame (at the sweep's timestamp) into the
    keyframe's LiDAR frame (at the keyframe's timestamp). `time_lag_s` = keyframe time - sweep time >= 0.
    """

    sample_data_token: str
    path: Path
    timestamp_us: int
    time_lag_s: float
    lidar_from_sweep: np.ndarray  # (4, 4) float64


@dataclass(frozen=True)
class KeyframeRecord:
    """Everything known about one annotated keyframe, without loading any array.

    `lidarseg_path` is None where the dataset has no point labels for the keyframe. `sweeps` are the
    previous LiDAR sweeps, nearest first, as many as were asked for and exist in the scene; they follow
    the `prev` links as the devkit's `from_file_multisweep` does, so a previous keyframe's own LiDAR
    counts as a sweep once the chain reaches it.
    `prev_sample_token`/`next_sample_token` are the adjacent keyframes of the same scene ("" at the
    scene's ends), with their timestamps (0 when absent).
    """

    dataset: str
    scene_token: str
    scene_name: str
    sample_token: str
    lidar_token: str
    timestamp_us: int
    lidar_path: Path
    lidarseg_path: Path | None
    global_from_lidar: np.ndarray  # (4, 4) float64, at the keyframe's LiDAR timestamp
    cameras: tuple[CameraFrame, ...]
    sweeps: tuple[SweepFrame, ...]
    prev_sample_token: str
    next_sample_token: str
    prev_timestamp_us: int
    next_timestamp_us: int


@dataclass(frozen=True)
class SceneRecord:
    """One scene (nuScenes scene, SemanticKITTI sequence): its name and its samples in time order."""

    name: str
    sample_tokens: tuple[str, ...]


@dataclass(frozen=True)
class LidarScan:
    """One LiDAR sweep with its labels, in its own LiDAR frame.

    Attributes:
        xyz: (N, 3) float32, metres.
        intensity: (N,) float32, reflectance as the sensor reports it.
        ring: (N,) uint8 beam index (0 where the format has none).
        label: (N,) uint8 learning class 1..K, 0 = ignore (all 0 where the sample has no labels).
    """

    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


@dataclass(frozen=True)
class CameraTruth:
    """Annotation maps of one camera image, where a dataset has them (the synthetic world does).

    Attributes:
        class_map: (H, W) int16 learning class per pixel (0 = ignore, sky).
        instance: (H, W) int32 object id per pixel, 0 for stuff.
    """

    class_map: np.ndarray
    instance: np.ndarray


@dataclass(frozen=True)
class CameraImages:
    """A sample's camera images in shard order: (H, W, 3) uint8 RGB each, and the cameras' annotation
    maps where the superpixel backend reads them (else None)."""

    rgb: tuple[np.ndarray, ...]
    truth: tuple[CameraTruth, ...] | None = None


@dataclass(frozen=True)
class DatasetInfo:
    """What a scans group records of its dataset: the name outputs store, the learning classes, and
    whether its records carry real poses (`DatasetAdapter.has_poses`)."""

    name: str
    class_names: tuple[str, ...]
    has_poses: bool


@dataclass(frozen=True)
class SweepCloud:
    """One previous sweep, as the dense cloud takes it: its points and how to bring them into the
    keyframe's LiDAR frame.

    Attributes:
        xyz: (Ns, 3) float32 in the sweep's own LiDAR frame, metres.
        intensity: (Ns,) float32.
        lidar_from_sweep: (4, 4) float64, sweep LiDAR frame -> keyframe LiDAR frame.
        time_lag_s: keyframe time - sweep time, seconds (>= 0).
    """

    xyz: np.ndarray
    intensity: np.ndarray
    lidar_from_sweep: np.ndarray
    time_lag_s: float
