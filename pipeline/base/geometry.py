"""Rigid transforms and the pinhole projection, in float64. Pure functions: no I/O, no plotting.

Conventions:
- A rigid transform is a (4, 4) float64 matrix named `target_from_source`; it maps homogeneous points
  of the source frame into the target frame, and transforms compose right to left with `@`:
  `cam_from_lidar = cam_from_ego @ ego_from_global @ global_from_ego @ ego_from_lidar`.
- Points are (N, 3) arrays, one point per row. Everything is computed in float64, because global
  nuScenes coordinates are in the thousands of metres, where float32 keeps only ~0.5 mm steps.
- Quaternions are (w, x, y, z), as in the nuScenes tables and pyquaternion.
"""

from __future__ import annotations

import logging
from typing import Sequence

import numpy as np

from superflow.pipeline.base.errors import CalibrationError

logger = logging.getLogger(__name__)

UNIT_QUATERNION_TOLERANCE = 1e-6


def rotation_from_quaternion(q_wxyz: Sequence[float] | np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion.

    Args:
        q_wxyz: (4,) quaternion (w, x, y, z); its norm must be 1 within `UNIT_QUATERNION_TOLERANCE`.

    Returns:
        (3, 3) float64 rotation matrix R, so that `R @ v` rotates the column vector v.

    Raises:
        CalibrationError: the input is not 4 finite numbers or not a unit quaternion. The message does
            not know which record it came from; the caller re-raises it naming the token.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise CalibrationError(f"expected a quaternion of 4 finite numbers (w, x, y, z), got {q_wxyz!r}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > UNIT_QUATERNION_TOLERANCE:
        raise CalibrationError(
            f"rotation {q.tolist()} is not a unit quaternion (norm {norm:.9f}, tolerance "
            f"{UNIT_QUATERNION_TOLERANCE}); fix the calibration or pose record"
        )
    # Normalise what the tolerance let through, as pyquaternion does, so we match the devkit to ~1e-16.
    w, x, y, z = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def quaternion_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix, with w >= 0 (Shepperd's method).

    Args:
        rotation: (3, 3) rotation matrix.

    Returns:
        (4,) float64 unit quaternion with non-negative w.
    """
    r = np.asarray(rotation, dtype=np.float64)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    # w when the trace is positive (then w > 1/2), else the largest diagonal entry's component, so the
    # square root is never taken of a tiny number.
    if trace > 0.0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    out = np.asarray(q, dtype=np.float64)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def transform_from(rotation: np.ndarray, translation: Sequence[float] | np.ndarray) -> np.ndarray:
    """The rigid transform `target_from_source` that rotates then translates: p_t = R @ p_s + t.

    Args:
        rotation: (3, 3) rotation matrix (source axes expressed in the target frame).
        translation: (3,) position of the source origin in the target frame, metres.

    Returns:
        (4, 4) float64 homogeneous transform.
    """
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    if r.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"expected rotation (3, 3) and translation (3,), got {r.shape} and {t.shape}")
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = r
    out[:3, 3] = t
    return out


def invert_transform(target_from_source: np.ndarray) -> np.ndarray:
    """The rigid inverse `source_from_target` = [R^T | -R^T t], exact for a rotation R.

    Args:
        target_from_source: (4, 4) rigid transform.

    Returns:
        (4, 4) float64 rigid transform. Unlike `np.linalg.inv` it keeps the bottom row exactly
        (0, 0, 0, 1) and the rotation block exactly orthogonal up to the input's own error.
    """
    t = np.asarray(target_from_source, dtype=np.float64)
    if t.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got {t.shape}")
    r_t = t[:3, :3].T
    out = np.eye(4, dtype=np.float64)
    out[:3, :3] = r_t
    out[:3, 3] = -r_t @ t[:3, 3]
    return out


def transform_points(target_from_source: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points from the source frame into the target frame.

    Args:
        target_from_source: (4, 4) rigid transform.
        points: (N, 3) points in the source frame, any float dtype.

    Returns:
        (N, 3) float64 points in the target frame.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"expected points of shape (N, 3), got {p.shape}")
    t = np.asarray(target_from_source, dtype=np.float64)
    out = p @ t[:3, :3].T
    # Column by column: broadcasting the (3,) translation over (N, 3) runs a 3-element inner loop per
    # row, ~10x slower on a LiDAR sweep (same IEEE additions, so the result is bit-identical).
    for axis in range(3):
        out[:, axis] += t[axis, 3]
    return out


def distort(x: np.ndarray, y: np.ndarray, distortion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brown-Conrady lens distortion of normalised image coordinates (x = X/Z, y = Y/Z, optical frame).

    `distortion` is (k1, k2, p1, p2, k3), OpenCV's order, which is also Waymo's camera model
    (`camera_model.cc`): with r2 = x^2 + y^2 and d = 1 + k1 r2 + k2 r2^2 + k3 r2^3,
    x_d = x d + 2 p1 x y + p2 (r2 + 2 x^2) and y_d = y d + p1 (r2 + 2 y^2) + 2 p2 x y.
    """
    k1, k2, p1, p2, k3 = (float(v) for v in np.asarray(distortion, dtype=np.float64).reshape(5))
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y


def distortion_radius(distortion: np.ndarray) -> float:
    """The normalised radius up to which the radial distortion r (1 + k1 r^2 + k2 r^4 + k3 r^6) still grows
    with r (inf when it always does). Beyond it the polynomial folds back, and points far outside the field
    of view would land inside the image: `project_to_image` drops them."""
    k1, k2, _, _, k3 = (float(v) for v in np.asarray(distortion, dtype=np.float64).reshape(5))
    # d/dr = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6; its smallest positive root in s = r^2.
    roots = np.roots(np.trim_zeros(np.array([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]), "f"))
    positive = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    return float(np.sqrt(min(positive))) if positive else float("inf")


def project_to_image(
    cam_from_lidar: np.ndarray,
    intrinsics: np.ndarray,
    points: np.ndarray,
    width: int,
    height: int,
    min_depth: float = 1.0,
    distortion: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project LiDAR points into a pinhole camera, with the nuScenes devkit's visibility rule.

    The rule is that of `NuScenesExplorer.map_pointcloud_to_image`: a point is kept when
    depth > min_depth, 1 < u < width - 1 and 1 < v < height - 1 (strict inequalities; the one-pixel
    margin and the minimum depth drop points on the camera casing). With `distortion` (k1, k2, p1, p2,
    k3) not all zero, the normalised coordinates are distorted (`distort`) before K, and points beyond
    `distortion_radius` are not kept; all zero (or None) is the plain pinhole, computed as before.

    Args:
        cam_from_lidar: (4, 4) transform from the LiDAR frame to the camera frame (x right, y down,
            z forward).
        intrinsics: (3, 3) pinhole matrix K; pixel = K @ p_cam / p_cam.z, pixel centres at integers.
        points: (N, 3) points in the LiDAR frame.
        width: image width in pixels.
        height: image height in pixels.
        min_depth: points at camera depth <= min_depth (metres) are not kept.
        distortion: (5,) lens distortion (k1, k2, p1, p2, k3), or None for a pinhole camera.

    Returns:
        uv: (N, 2) float64 pixel coordinates (u = column, v = row) of every point; meaningless where
            mask is False (behind the camera they may be inf or mirrored).
        depth: (N,) float64 camera-frame z of every point, metres.
        mask: (N,) bool, True for the points the devkit would keep.
    """
    # 1. LiDAR frame -> camera frame.
    p_cam = transform_points(cam_from_lidar, points)
    depth = p_cam[:, 2]
    # 2. Perspective division. Points at z = 0 give inf/nan; they are masked out by the depth test.
    k = np.asarray(intrinsics, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"expected (3, 3) intrinsics, got {k.shape}")
    if distortion is not None and np.any(np.asarray(distortion) != 0):
        return _project_distorted(p_cam, k, np.asarray(distortion, dtype=np.float64), width, height, min_depth)
    homogeneous = p_cam @ k.T
    with np.errstate(divide="ignore", invalid="ignore"):
        # Per column for the same reason as in `transform_points` (a 2-wide broadcast is ~5x slower).
        uv = np.empty((homogeneous.shape[0], 2), dtype=np.float64)
        np.divide(homogeneous[:, 0], homogeneous[:, 2], out=uv[:, 0])
        np.divide(homogeneous[:, 1], homogeneous[:, 2], out=uv[:, 1])
    # 3. The devkit's keep rule, in its order.
    mask = depth > min_depth
    mask &= uv[:, 0] > 1
    mask &= uv[:, 0] < width - 1
    mask &= uv[:, 1] > 1
    mask &= uv[:, 1] < height - 1
    return uv, depth, mask


def _project_distorted(p_cam: np.ndarray, k: np.ndarray, distortion: np.ndarray, width: int, height: int,
                       min_depth: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`project_to_image` for a camera with lens distortion (K's last row must be (0, 0, 1))."""
    if not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"a distorted camera needs intrinsics with last row (0, 0, 1), got {k[2].tolist()}")
    depth = p_cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = p_cam[:, 0] / depth, p_cam[:, 1] / depth
    limit = distortion_radius(distortion)
    with np.errstate(invalid="ignore", over="ignore"):
        inside = x * x + y * y < limit * limit
        xd, yd = distort(x, y, distortion)
    uv = np.empty((p_cam.shape[0], 2), dtype=np.float64)
    uv[:, 0] = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
    uv[:, 1] = k[1, 1] * yd + k[1, 2]
    mask = depth > min_depth
    mask &= inside
    mask &= uv[:, 0] > 1
    mask &= uv[:, 0] < width - 1
    mask &= uv[:, 1] > 1
    mask &= uv[:, 1] < height - 1
    return uv, depth, mask
