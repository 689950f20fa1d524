"""Point-to-pixel projection of a cloud into a sample's cameras: what the project, unify and sweeps
stages and the view-consistency rule share.

The visibility rule is the nuScenes devkit's (depth > 1 m, 1 < u < W-1, 1 < v < H-1, see
`superflow.pipeline.base.geometry.project_to_image`), computed in float64; pixel coordinates are stored
in float32 (at most ~6e-5 px of rounding at u = 1600).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.geometry import project_to_image


@dataclass(frozen=True)
class CameraGeometry:
    """What projection needs of one camera of a sample.

    Attributes:
        cam_from_lidar: (4, 4) float64, keyframe LiDAR frame -> camera frame at the camera's timestamp.
        intrinsics: (3, 3) float64 pinhole matrix K.
        width: image width, pixels.
        height: image height, pixels.
        distortion: (5,) float64 lens distortion (k1, k2, p1, p2, k3), or None (pinhole).
    """

    cam_from_lidar: np.ndarray
    intrinsics: np.ndarray
    width: int
    height: int
    distortion: np.ndarray | None = None


@dataclass(frozen=True)
class PixelPairs:
    """Point-to-pixel pairs, sorted by camera then point index.

    Attributes:
        point_index: (P,) int32 index of the point in the cloud that was projected.
        camera: (P,) uint8 camera index, in the sample's camera order.
        uv: (P, 2) float32 pixel coordinates (u = column, v = row), pixel centres at integers.
        num_points: N, the size of the projected cloud (`point_index` < N).
    """

    point_index: np.ndarray
    camera: np.ndarray
    uv: np.ndarray
    num_points: int

    def __len__(self) -> int:
        return int(self.point_index.shape[0])


def point_pixel_pairs(xyz: np.ndarray, cameras: Sequence[CameraGeometry], *, min_depth: float = 1.0) -> PixelPairs:
    """Project a cloud into every camera and keep the pairs the devkit's rule keeps.

    Args:
        xyz: (N, 3) points in the keyframe LiDAR frame, metres.
        cameras: the sample's cameras, in order.
        min_depth: minimum camera depth, metres.

    Returns:
        The pairs of all cameras; a point seen by two cameras appears twice.
    """
    n = int(xyz.shape[0])
    points = np.asarray(xyz, dtype=np.float64)
    extent = float(np.abs(points).max()) if n else 0.0
    indices, cams, uvs = [], [], []
    for c, cam in enumerate(cameras):
        # The devkit's rule runs on the points that can pass it; a cheap, conservative cull finds them.
        candidates = candidate_points(cam, points, min_depth, extent)
        uv, _, keep = project_to_image(cam.cam_from_lidar, cam.intrinsics, points[candidates], cam.width, cam.height,
                                       min_depth, distortion=cam.distortion)
        idx = candidates[keep]
        indices.append(idx.astype(np.int32))
        cams.append(np.full(idx.shape[0], c, dtype=np.uint8))
        uvs.append(uv[keep].astype(np.float32))
    if not indices:
        return PixelPairs(np.zeros(0, np.int32), np.zeros(0, np.uint8), np.zeros((0, 2), np.float32), n)
    return PixelPairs(np.concatenate(indices), np.concatenate(cams), np.concatenate(uvs).reshape(-1, 2), n)


CULL_MARGIN = 1e-6
"""Slack of the cull, relative to the cloud's extent: ~1e9 times float64's rounding of the same sums, so
the cull never drops a point the exact rule keeps."""


def candidate_points(cam: CameraGeometry, points: np.ndarray, min_depth: float, extent: float | None = None) -> np.ndarray:
    """Indices of the points that may pass `project_to_image`'s rule for ``cam``: a superset, increasing.

    In front of the camera (depth above ``min_depth``) and, for a pinhole camera, inside the wedge
    through the image's left and right edges (the rule's column bounds before the division), each
    with a margin; a distorted camera is culled by depth alone. The rule is then evaluated exactly on
    these points, row by row as on the whole cloud, so the kept points and their pixels are the same.

    Args:
        cam: the camera.
        points: (N, 3) float64 in the LiDAR frame.
        min_depth: the rule's minimum depth, metres.
        extent: the largest absolute coordinate of ``points`` (computed when None).
    """
    if points.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    t = np.asarray(cam.cam_from_lidar, dtype=np.float64)
    reach = 1.0 + (float(np.abs(points).max()) if extent is None else extent) * 3.0 + float(np.abs(t[:3, 3]).sum())
    pinhole = cam.distortion is None or not np.any(np.asarray(cam.distortion) != 0)
    if not pinhole or min_depth <= CULL_MARGIN * reach:  # the wedge below holds for z > 0 only
        return np.flatnonzero(points @ t[2, :3] > min_depth - t[2, 3] - CULL_MARGIN * reach)
    k = np.asarray(cam.intrinsics, dtype=np.float64)
    # u = (fx x + s y + cx z) / z for the camera-frame point (x, y, z): for z > 0, 1 < u < W - 1 means
    # (1 - cx) z < fx x + s y < (W - 1 - cx) z. Both sides as one (N, 3) @ (3, 2) product.
    rows = np.stack([t[2, :3], k[0, 0] * t[0, :3] + k[0, 1] * t[1, :3]], axis=1)
    shift = np.array([t[2, 3], k[0, 0] * t[0, 3] + k[0, 1] * t[1, 3]])
    depth_across = points @ rows
    depth, across = depth_across[:, 0], depth_across[:, 1]
    depth += shift[0]
    across += shift[1]
    slack = CULL_MARGIN * reach * (1.0 + abs(k[0, 0]) + abs(k[0, 1]) + abs(k[0, 2]) + cam.width)
    inside = depth > min_depth - CULL_MARGIN * reach
    inside &= across > (1.0 - k[0, 2]) * depth - slack
    inside &= across < (cam.width - 1.0 - k[0, 2]) * depth + slack
    return np.flatnonzero(inside)


def pixel_of(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (row, column) integer pixel a projected point falls in.

    Pixel (row v, column u) covers [u, u+1) x [v, v+1) of the projected coordinates ((0, 0) is the
    image's top-left corner), the convention of the synthetic world's renderer and ground truth.

    Args:
        uv: (P, 2) pixel coordinates inside the devkit's bounds (1 < u < W-1, 1 < v < H-1).

    Returns:
        rows (P,) int64 and columns (P,) int64.
    """
    cols = np.floor(uv[:, 0]).astype(np.int64)
    rows = np.floor(uv[:, 1]).astype(np.int64)
    return rows, cols
