"""The synthetic world's rotations about the axes and its nuScenes pose records.

Everything else about rigid transforms (building, inverting, applying them, quaternions) is the
pipeline's `superflow.pipeline.base.geometry`, which the world uses as the reader does. Conventions:
rotations are (3, 3) float64, transforms (4, 4) float64 named `target_from_source`, quaternions
(w, x, y, z) like nuScenes and pyquaternion.
"""

from __future__ import annotations

import numpy as np

from superflow.pipeline.base.geometry import quaternion_from_rotation


def rotation_x(angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by `angle` radians about +x (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by `angle` radians about +y (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by `angle` radians about +z (right-handed, counter-clockwise seen from above)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_record(transform: np.ndarray) -> tuple[list[float], list[float]]:
    """(translation [x, y, z], rotation [w, x, y, z]) lists of a (4, 4) transform, as nuScenes tables store them."""
    translation = [float(v) for v in transform[:3, 3]]
    rotation = [float(v) for v in quaternion_from_rotation(transform[:3, :3])]
    return translation, rotation
