"""Ground truth that the nuScenes format lacks, written beside a synthetic dataset.

The nuScenes tables never reference these files; the synthetic world's adapter (`adapter.py`) reads the
camera maps for the `synthetic_gt` superpixel backend, and tests and quality measures read the rest.
Layout under `<dataroot>/superflow_gt/<version>/`:

- `meta.json`: generator config, rig summary and the conventions below.
- `camera/<camera sample_data token>_class.png`: (H, W) uint8 raw nuScenes-lidarseg class (0..31) of the
  surface seen through each pixel centre; 0 ("noise") where the ray hits nothing (sky).
- `camera/<token>_instance.png`: (H, W) uint16 object id (1..65535, unique within a scene, the
  `object_id` of `tracks.json`); 0 for the ground and the sky.
- `camera/<token>_depth.png`: (H, W) uint16 camera depth z in metres * 256 (KITTI convention), 0 = none.
- `lidar/<LIDAR_TOP keyframe sample_data token>_instance.bin`: uint16 object id per point, same order as
  the `.pcd.bin` (the lidarseg `.bin` holds the class).
- `tracks.json`: per scene, every object with its raw class, size (l, w, h), annotation instance token
  (null for stuff such as buildings), whether it moves, and its pose (global_from_object as
  translation + (w, x, y, z) rotation; origin at the centre of its footprint on the ground) at every
  keyframe's LiDAR timestamp, with `present` false where a mover has left the simulated road.

Pixel (row v, column u) covers [u, u+1) x [v, v+1) in the devkit's projected coordinates, so a point
projected to (u, v) reads the maps at [floor(v), floor(u)].
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError

GT_FOLDER = "superflow_gt"


@dataclass(frozen=True)
class CameraGroundTruth:
    """Per-pixel truth of one camera image: raw class (H, W) uint8, object id (H, W) uint16 and depth
    (H, W) float32 metres (0 where nothing was hit)."""

    raw_class: np.ndarray
    instance: np.ndarray
    depth_m: np.ndarray


def gt_root(dataroot: Path, version: str) -> Path:
    """The ground-truth folder of a dataset version."""
    return Path(dataroot) / GT_FOLDER / version


def camera_gt_paths(dataroot: Path, version: str, camera_token: str) -> tuple[Path, Path, Path]:
    """(class, instance, depth) PNG paths of one camera sample_data."""
    base = gt_root(dataroot, version) / "camera"
    return tuple(base / f"{camera_token}_{kind}.png" for kind in ("class", "instance", "depth"))  # type: ignore[return-value]


def _read_png(path: Path, dtype: type) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataFileError(f"ground-truth image {path} is missing or unreadable; regenerate the world with "
                            "`superflow-pipeline synth`")
    if image.dtype != dtype or image.ndim != 2:
        raise DataFileError(f"ground-truth image {path} is {image.dtype} {image.shape}, expected a 2D {dtype.__name__}")
    return image


def load_camera_gt(dataroot: Path, version: str, camera_token: str) -> CameraGroundTruth:
    """Read the class, object-id and depth maps of one camera sample_data token."""
    class_path, instance_path, depth_path = camera_gt_paths(dataroot, version, camera_token)
    depth = _read_png(depth_path, np.uint16).astype(np.float32) / 256.0
    return CameraGroundTruth(_read_png(class_path, np.uint8), _read_png(instance_path, np.uint16), depth)


def load_camera_labels(dataroot: Path, version: str, camera_token: str) -> tuple[np.ndarray, np.ndarray]:
    """(raw class (H, W) uint8, object id (H, W) uint16) of one camera sample_data: the maps without depth."""
    class_path, instance_path, _ = camera_gt_paths(dataroot, version, camera_token)
    return _read_png(class_path, np.uint8), _read_png(instance_path, np.uint16)


def lidar_gt_path(dataroot: Path, version: str, lidar_token: str) -> Path:
    """Path of the per-point object ids of one LIDAR_TOP keyframe."""
    return gt_root(dataroot, version) / "lidar" / f"{lidar_token}_instance.bin"


def encode_png(image: np.ndarray) -> bytes:
    """Lossless PNG bytes of a uint8 or uint16 (H, W) image."""
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise DataFileError(f"could not encode a {image.dtype} {image.shape} PNG; check the image array")
    return data.tobytes()


def depth_to_png(depth_m: np.ndarray) -> np.ndarray:
    """Depth (H, W) float metres -> uint16 metres*256, clipped to 255.99 m; 0 stays 0."""
    return np.clip(np.round(depth_m * 256.0), 0, 65535).astype(np.uint16)


def load_lidar_instances(dataroot: Path, version: str, lidar_token: str) -> np.ndarray:
    """Object id per point (N,) uint16 of one LIDAR_TOP keyframe."""
    path = lidar_gt_path(dataroot, version, lidar_token)
    if not path.is_file():
        raise DataFileError(f"LiDAR ground truth {path} is missing; regenerate the world with `superflow-pipeline synth`")
    return np.fromfile(path, dtype=np.uint16)


def load_tracks(dataroot: Path, version: str) -> dict[str, Any]:
    """The parsed `tracks.json` ({"scenes": [{"scene_token", "scene_name", "objects": [...]}, ...]})."""
    path = gt_root(dataroot, version) / "tracks.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise MissingTableError(f"{path} is missing or not JSON ({error}); regenerate the world with "
                                "`superflow-pipeline synth`") from error
