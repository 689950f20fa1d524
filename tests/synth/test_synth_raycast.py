"""Known answers for the synthetic world's geometry: quaternions, ray-primitive hits, culling."""

from __future__ import annotations

import numpy as np
import pytest
from pyquaternion import Quaternion

from superflow.synth.culling import camera_rects, lidar_rects
from superflow.synth.raycast import GROUND, MISS, PrimitiveArrays, box_corners, cast
from superflow.synth.shapes import BOX, CYLINDER, ELLIPSOID
from superflow.pipeline.base.geometry import quaternion_from_rotation, rotation_from_quaternion, transform_from
from superflow.synth.transforms import rotation_x, rotation_z


def _prims(kinds: list[int], poses: list[np.ndarray], halves: list[tuple[float, float, float]]) -> PrimitiveArrays:
    world_from_local = np.array(poses)
    half = np.array(halves, dtype=np.float64)
    n = len(kinds)
    return PrimitiveArrays(
        kind=np.array(kinds, dtype=np.int8), world_from_local=world_from_local, half_extent=half,
        raw_class=np.arange(n, dtype=np.uint8) + 9, instance=np.arange(n, dtype=np.uint16) + 1,
        albedo=np.ones((n, 3), dtype=np.float32), texture=np.zeros(n, dtype=np.int8),
        corners=box_corners(world_from_local, half),
    )


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.9, np.pi])
def test_quaternion_round_trip_matches_pyquaternion(yaw: float) -> None:
    rotation = rotation_z(yaw) @ rotation_x(0.3)
    q = quaternion_from_rotation(rotation)
    assert q[0] >= 0.0
    np.testing.assert_allclose(Quaternion(q).rotation_matrix, rotation, atol=1e-12)
    np.testing.assert_allclose(rotation_from_quaternion(q), rotation, atol=1e-12)


def test_rays_hit_box_cylinder_ellipsoid_and_ground_at_known_distances() -> None:
    # Three unit-half-size solids 10 m ahead along +x at different lateral offsets, origin 1 m above ground.
    prims = _prims([BOX, CYLINDER, ELLIPSOID],
                   [transform_from(rotation_z(0.5), [10.0, 0.0, 1.0]), transform_from(np.eye(3), [10.0, 5.0, 1.0]),
                    transform_from(np.eye(3), [10.0, -5.0, 1.0])],
                   [(1.0, 1.0, 1.0), (1.0, 1.0, 1.0), (2.0, 1.0, 1.0)])
    origin = np.array([0.0, 0.0, 1.0])
    targets = np.array([[10.0, 5.0, 1.0], [10.0, -5.0, 1.0], [1.0, 0.0, 0.0]])
    dirs = (targets - origin)
    dirs[:3] /= np.linalg.norm(dirs[:3], axis=1, keepdims=True)
    grid = np.concatenate([[[1.0, 0.0, 0.0]], dirs[:3]])[None]  # (1, 4, 3)
    rects = [(i, 0, 1, 0, 4) for i in range(3)]
    hits = cast(origin, grid, prims, rects, max_t=100.0)
    # Box rotated by 0.5 rad: the ray along +x enters where |x'|=1 or |y'|=1 in the box frame.
    expected_box = 10.0 - 1.0 / np.cos(0.5)
    np.testing.assert_allclose(hits.t[0, 0], expected_box, atol=1e-9)
    np.testing.assert_allclose(hits.t[0, 1], np.hypot(10.0, 5.0) - 1.0, atol=1e-3)  # cylinder radius 1
    # Ellipsoid semi-axis 2 along x: the ray towards its centre enters 2*1/|(2cos, sin)| before it.
    direction = np.array([10.0, -5.0]) / np.hypot(10.0, 5.0)
    entry = 1.0 / np.hypot(direction[0] / 2.0, direction[1] / 1.0)
    np.testing.assert_allclose(hits.t[0, 2], np.hypot(10.0, 5.0) - entry, atol=1e-9)
    np.testing.assert_allclose(hits.t[0, 3], np.sqrt(2.0), atol=1e-12)  # 45 deg down from 1 m: ground
    assert hits.prim[0].tolist() == [0, 1, 2, GROUND]
    np.testing.assert_allclose(hits.normal[:, 0, 3], [0.0, 0.0, 1.0])


def test_sky_ray_misses_and_nearest_surface_wins() -> None:
    near = transform_from(np.eye(3), [5.0, 0.0, 1.0])
    far = transform_from(np.eye(3), [9.0, 0.0, 1.0])
    prims = _prims([BOX, BOX], [far, near], [(1.0, 1.0, 1.0), (1.0, 1.0, 1.0)])
    grid = np.array([[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    hits = cast(np.array([0.0, 0.0, 1.0]), grid, prims, [(0, 0, 1, 0, 2), (1, 0, 1, 0, 2)], max_t=100.0)
    assert hits.prim[0].tolist() == [1, MISS]
    np.testing.assert_allclose(hits.t[0, 0], 4.0)
    np.testing.assert_allclose(hits.normal[:, 0, 0], [-1.0, 0.0, 0.0])
    assert np.isinf(hits.t[0, 1])


def _full_rects(n: int, rows: int, cols: int) -> list[tuple[int, int, int, int, int]]:
    return [(i, 0, rows, 0, cols) for i in range(n)]


def test_culling_rectangles_never_lose_a_hit() -> None:
    rng = np.random.default_rng(3)
    n = 60
    poses = [transform_from(rotation_z(rng.uniform(-np.pi, np.pi)), [rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(0.0, 3.0)])
             for _ in range(n)]
    kinds = [int(k) for k in rng.integers(0, 3, n)]
    halves = [tuple(rng.uniform(0.2, 4.0, 3)) for _ in range(n)]
    # A cylinder's half extent is (radius, radius, half height).
    halves = [(h[0], h[0], h[2]) if k == CYLINDER else h for k, h in zip(kinds, halves)]
    prims = _prims(kinds, poses, halves)
    origin = np.array([0.3, -0.2, 1.8])
    # LiDAR-like grid: 16 rings x 360 azimuths around the sensor.
    azimuth = 2.0 * np.pi * np.arange(360) / 360
    elevation = np.deg2rad(np.linspace(-30.0, 10.0, 16))[:, None]
    grid = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                     np.broadcast_to(np.sin(elevation), (16, 360))], axis=-1)
    lidar_from_global = transform_from(np.eye(3), -origin)
    culled = cast(origin, grid, prims, lidar_rects(prims.corners, lidar_from_global, 16, 360, 80.0), 80.0)
    full = cast(origin, grid, prims, _full_rects(n, 16, 360), 80.0)
    np.testing.assert_array_equal(culled.prim, full.prim)
    # Pinhole camera looking along +x (camera z forward, x right, y down).
    cam_axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    global_from_cam = transform_from(cam_axes, origin)
    k = np.array([[60.0, 0.0, 48.0], [0.0, 60.0, 27.0], [0.0, 0.0, 1.0]])
    u = (np.arange(96) + 0.5 - 48.0) / 60.0
    v = (np.arange(54) + 0.5 - 27.0) / 60.0
    rays_cam = np.stack([np.broadcast_to(u, (54, 96)), np.broadcast_to(v[:, None], (54, 96)), np.ones((54, 96))], axis=-1)
    dirs = rays_cam @ cam_axes.T
    cam_from_global = np.linalg.inv(global_from_cam)
    culled = cast(origin, dirs, prims, camera_rects(prims.corners, cam_from_global, k, 96, 54, 200.0), 200.0)
    full = cast(origin, dirs, prims, _full_rects(n, 54, 96), 200.0)
    np.testing.assert_array_equal(culled.prim, full.prim)


def test_tilted_and_yawed_primitives_report_the_same_face_normals() -> None:
    # A box pitched by 90 deg about x is the general-rotation path; a yawed twin is the fast path.
    origin = np.array([0.0, 0.0, 1.0])
    grid = np.array([[[1.0, 0.0, 0.0]]])
    for rotation in (rotation_x(np.pi / 2), rotation_z(np.pi / 2)):
        prims = _prims([BOX], [transform_from(rotation, [6.0, 0.0, 1.0])], [(0.5, 2.0, 0.5)])
        hits = cast(origin, grid, prims, [(0, 0, 1, 0, 1)], max_t=100.0)
        expected_t = 5.5 if rotation[2, 2] < 0.5 else 4.0  # x half extent 0.5 after pitch; 2.0 after yaw
        np.testing.assert_allclose(hits.t[0, 0], expected_t, atol=1e-9)
        np.testing.assert_allclose(hits.normal[:, 0, 0], [-1.0, 0.0, 0.0], atol=1e-6)
