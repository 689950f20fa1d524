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
    indices, cams, uvs = [], [], []
    for c, cam in enumerate(cameras):
        uv, _, keep = project_to_image(cam.cam_from_lidar, cam.intrinsics, xyz, cam.width, cam.height, min_depth,
                                       distortion=cam.distortion)
        idx = np.flatnonzero(keep)
        indices.append(idx.astype(np.int32))
        cams.append(np.full(idx.shape[0], c, dtype=np.uint8))
        uvs.append(uv[idx].astype(np.float32))
    if not indices:
        return PixelPairs(np.zeros(0, np.int32), np.zeros(0, np.uint8), np.zeros((0, 2), np.float32), n)
    return PixelPairs(np.concatenate(indices), np.concatenate(cams), np.concatenate(uvs).reshape(-1, 2), n)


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
