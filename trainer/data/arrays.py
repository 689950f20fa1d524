"""What one loaded sample looks like before collation: plain numpy arrays, cheap to pickle across workers.

Ids are still sample-local here (as stored in the shards); `collate.collate_triplets` makes them
batch-global. Pure helpers for the per-point input features and the dense-sweep cut live here too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Input feature channels of both clouds (F = 2): scaled intensity, then the time lag in seconds.
# The keyframe cloud has lag 0 everywhere, so a backbone sees the same layout for both densities.
NUM_POINT_FEATURES = 2


@dataclass
class CloudArrays:
    """One point cloud of one sample.

    Attributes:
        xyz: (n, 3) float32, metres, keyframe LiDAR frame (after augmentation, if any).
        features: (n, 2) float32, (intensity * intensity_scale, time_lag_s).
        superpoint: (n,) int32 sample-local superpixel id, -1 = none.
        label: (n,) uint8 class id, 0 = ignore (all 0 for the dense cloud).
    """

    xyz: np.ndarray
    features: np.ndarray
    superpoint: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.xyz.shape[0])


@dataclass
class FrameArrays:
    """One frame (a keyframe of some sample): its clouds and its superpixels.

    Attributes:
        token: sample token of the frame.
        sparse: the keyframe cloud.
        dense: the keyframe + sweeps cloud, None when not loaded.
        pooled: (m, E) float16 pooled teacher features, row k = superpixel k.
        pixel_count: (m,) int32.
        point_count: (m,) int32.
        class_id: (m,) int16, -1 for class-agnostic backends.
        aug_from_lidar: (4, 4) float64 augmentation applied to both clouds (identity if none).
    """

    token: str
    sparse: CloudArrays
    dense: CloudArrays | None
    pooled: np.ndarray
    pixel_count: np.ndarray
    point_count: np.ndarray
    class_id: np.ndarray
    aug_from_lidar: np.ndarray

    @property
    def num_superpixels(self) -> int:
        return int(self.pooled.shape[0])


@dataclass
class SampleItem:
    """What `ShardStream` yields for one sample: the frame at t and, if temporal, its neighbours.

    At a scene end the sample itself (independently augmented) stands in for the missing neighbour and
    the matching `*_is_fallback` flag is True.
    """

    current: FrameArrays
    prev: FrameArrays | None
    next: FrameArrays | None
    prev_is_fallback: bool
    next_is_fallback: bool


def point_features(intensity: np.ndarray, time_lag_s: np.ndarray | None, scale: float) -> np.ndarray:
    """(n, 2) float32 input features from (n,) intensity and (n,) time lag (None -> zeros)."""
    out = np.zeros((intensity.shape[0], NUM_POINT_FEATURES), dtype=np.float32)
    out[:, 0] = intensity * np.float32(scale)
    if time_lag_s is not None:
        out[:, 1] = time_lag_s
    return out


def dense_sweep_mask(time_lag_s: np.ndarray, max_sweeps: int | None) -> np.ndarray | None:
    """(D,) bool mask keeping the keyframe points and the `max_sweeps` nearest previous sweeps.

    A sweep is identified by its time lag (every point of one sweep shares it; the keyframe's own points
    have lag 0). Returns None when nothing is cut, so the caller can skip the copy.
    """
    if max_sweeps is None:
        return None
    lags = np.unique(time_lag_s[time_lag_s > 0.0])  # sorted ascending: nearest sweep first
    if lags.size <= max_sweeps:
        return None
    if max_sweeps == 0:
        return time_lag_s <= 0.0
    return time_lag_s <= lags[max_sweeps - 1]
