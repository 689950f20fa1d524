"""The per-camera ground-truth maps the synthetic world writes beside its nuScenes tables (read side).

The nuScenes tables never reference these files; the synthetic world's writer
(`superflow.synth.ground_truth`, which documents the whole layout) puts them under
`<dataroot>/superflow_gt/<version>/camera/<camera sample_data token>_{class,instance,depth}.png`.
The nuScenes adapter reads them for the `synthetic_gt` superpixel backend; a real nuScenes dataroot
has none, and asking for them there is a DataFileError that says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError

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
