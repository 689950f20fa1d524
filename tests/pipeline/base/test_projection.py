"""point_pixel_pairs culls before the devkit's rule: the pairs must be those of the rule on the whole cloud."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.geometry import project_to_image
from superflow.pipeline.base.projection import CameraGeometry, candidate_points, point_pixel_pairs

K = np.array([[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]])


def camera(yaw: float, shift: tuple[float, float, float], distortion: np.ndarray | None = None) -> CameraGeometry:
    """A camera looking along ``(cos yaw, sin yaw, 0)`` of the LiDAR frame (x right, y down, z forward)."""
    c, s = np.cos(yaw), np.sin(yaw)
    cam_from_lidar = np.eye(4)
    cam_from_lidar[:3, :3] = [[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]]
    cam_from_lidar[:3, 3] = shift
    return CameraGeometry(cam_from_lidar, K, 1600, 900, distortion)


def rule_on_whole_cloud(xyz: np.ndarray, cameras: list[CameraGeometry], min_depth: float) -> tuple[np.ndarray, np.ndarray]:
    indices, uvs = [], []
    for cam in cameras:
        uv, _, keep = project_to_image(cam.cam_from_lidar, cam.intrinsics, xyz, cam.width, cam.height, min_depth,
                                       distortion=cam.distortion)
        indices.append(np.flatnonzero(keep))
        uvs.append(uv[keep].astype(np.float32))
    return np.concatenate(indices), np.concatenate(uvs)


def boundary_points(cam: CameraGeometry, depth: float, eps: float) -> np.ndarray:
    """LiDAR points whose pixel is just inside and just outside u = 1, u = W - 1 and depth = 1."""
    lidar_from_cam = np.linalg.inv(cam.cam_from_lidar)
    pts = []
    for u in (1.0 - eps, 1.0 + eps, cam.width - 1.0 - eps, cam.width - 1.0 + eps):
        for z in (depth, 1.0 - 1e-12, 1.0 + 1e-12):
            x = (u - K[0, 2]) * z / K[0, 0]
            pts.append(lidar_from_cam @ np.array([x, 0.0, z, 1.0]))
    return np.array(pts)[:, :3]


@pytest.mark.parametrize("min_depth", [1.0, 0.0, -2.0])
def test_pairs_equal_the_rule_on_the_whole_cloud(min_depth: float) -> None:
    rng = np.random.default_rng(0)
    cameras = [camera(i * np.pi / 3 + 0.2, tuple(rng.normal(size=3) * 0.7)) for i in range(5)]
    cameras.append(camera(2.0, (0.1, -0.3, 0.2), np.array([-0.3, 0.1, 1e-3, -1e-3, 0.01])))
    cloud = np.concatenate([rng.normal(size=(20_000, 3)) * [25, 25, 2], rng.uniform(-2, 2, size=(5_000, 3))])
    edges = np.concatenate([boundary_points(cam, d, e) for cam in cameras[:5] for d in (3.0, 80.0) for e in (1e-9, 1e-6)])
    xyz = np.concatenate([cloud, edges]).astype(np.float32)
    pairs = point_pixel_pairs(xyz, cameras, min_depth=min_depth)
    index, uv = rule_on_whole_cloud(xyz, cameras, min_depth)
    assert np.array_equal(pairs.point_index, index.astype(np.int32))
    assert np.array_equal(pairs.uv.view(np.int32), uv.view(np.int32))  # the same bits, not just close
    assert len(pairs) > 1000 and pairs.num_points == xyz.shape[0]


def test_the_cull_is_a_superset_that_drops_most_points() -> None:
    rng = np.random.default_rng(1)
    cam = camera(0.3, (0.0, 0.2, -0.5))
    xyz = rng.normal(size=(10_000, 3)) * [30, 30, 2]
    kept = np.flatnonzero(project_to_image(cam.cam_from_lidar, K, xyz, 1600, 900)[2])
    candidates = candidate_points(cam, xyz, 1.0)
    assert np.isin(kept, candidates).all() and np.all(np.diff(candidates) > 0)
    assert candidates.size < 0.3 * xyz.shape[0]  # a ~70 degree field of view of the whole circle


def test_an_empty_cloud_gives_no_pair() -> None:
    pairs = point_pixel_pairs(np.zeros((0, 3), np.float32), [camera(0.0, (0.0, 0.0, 0.0))])
    assert len(pairs) == 0 and pairs.uv.shape == (0, 2) and pairs.num_points == 0
