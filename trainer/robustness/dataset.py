"""What the corruptions need from a dataset: beam count, ring ids, the intensity scale, class roles.

* Rings: nuScenes scans store the ring (0..31). SemanticKITTI's do not (stored as 0), so
  `derive_rings` bins the elevation angle atan2(z, |xy|) into the sensor's beam count (64 for the
  HDL-64E) over the scan's own elevation span, ring 0 lowest. The HDL-64E's lasers are not evenly
  spaced (1/3 deg above -8.33 deg, 1/2 deg below), so a derived ring is a band of similar elevation,
  not always one laser: beam missing and cross-sensor drop the right share of beams, at approximate
  boundaries.
* Intensity: the corruptions work on nuScenes' 0..255 scale; SemanticKITTI's remission (0..1) is
  multiplied by 255 before and divided after (`intensity_scale`). Every dataset the project reads
  stores an intensity, so none is invented.
* Class roles by name: ground classes (wet ground, snow's noise fit) and the vehicle classes incomplete
  echo thins out (Robo3D's nuScenes list; for SemanticKITTI its vehicle classes, our choice).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import ScanContext

NUSCENES_BEAMS = 32
KITTI_BEAMS = 64
GROUND_CLASSES = ("driveable_surface", "other_flat", "sidewalk", "road", "parking", "other-ground")
ECHO_CLASSES = ("bicycle", "bus", "car", "construction_vehicle", "motorcycle", "trailer", "truck", "other-vehicle")


def is_kitti(dataset: str) -> bool:
    """A SemanticKITTI-layout dataset (frames.parquet ``dataset`` starts with semantickitti)."""
    return dataset.lower().startswith("semantickitti")


def is_nuscenes(dataset: str) -> bool:
    """A nuScenes-layout dataset (frames.parquet ``dataset`` starts with nuscenes; the synthetic world too)."""
    return dataset.lower().startswith("nuscenes")


def num_beams(dataset: str) -> int:
    """The sensor's beam count: 64 for SemanticKITTI, else 32 (nuScenes, the synthetic world)."""
    return KITTI_BEAMS if is_kitti(dataset) else NUSCENES_BEAMS


def intensity_scale(dataset: str) -> float:
    """Factor from the stored intensity to the 0..255 scale."""
    return 255.0 if is_kitti(dataset) else 1.0


def scan_context(class_names: Sequence[str], dataset: str, *, min_ground_points: int = 1000) -> ScanContext:
    """The `ScanContext` of a dataset with learning classes ``class_names`` (ids 1..C)."""
    ids = {name: i + 1 for i, name in enumerate(class_names)}
    return ScanContext(num_rings=num_beams(dataset),
                       ground_ids=tuple(sorted(ids[n] for n in GROUND_CLASSES if n in ids)),
                       echo_ids=tuple(sorted(ids[n] for n in ECHO_CLASSES if n in ids)),
                       min_ground_points=min_ground_points)


def derive_rings(xyz: NDArray[np.floating], beams: int) -> NDArray[np.int64]:
    """(N,) ring ids 0..beams-1 from equal elevation bins over the scan's elevation span (0 lowest)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    elevation = np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1]))
    low, high = float(elevation.min()), float(elevation.max())
    if high <= low:
        return np.zeros(xyz.shape[0], dtype=np.int64)
    return np.clip(((elevation - low) / (high - low) * beams).astype(np.int64), 0, beams - 1)


def rings_of(xyz: NDArray[np.floating], stored: NDArray[np.integer], beams: int) -> NDArray[np.int64]:
    """The stored rings, or `derive_rings` when the dataset stores none (every ring 0)."""
    stored = np.asarray(stored, dtype=np.int64)
    if stored.size and int(stored.max()) > 0:
        return stored
    return derive_rings(xyz, beams)
