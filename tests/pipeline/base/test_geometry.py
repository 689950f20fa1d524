"""Known-answer tests of the rigid transforms and the devkit-rule projection."""

from __future__ import annotations

import numpy as np
import pytest
from pyquaternion import Quaternion

from superflow.pipeline.base.errors import CalibrationError
from superflow.pipeline.base.geometry import (
    distortion_radius,
    invert_transform,
    project_to_image,
    quaternion_from_rotation,
    rotation_from_quaternion,
    transform_from,
    transform_points,
)

# A forward camera on an ego frame (x forward, y left, z up): camera x = ego -y, y = ego -z, z = ego x.
CAM_FRONT_Q = [0.5, -0.5, 0.5, -0.5]
K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]])


def _random_unit_quaternions(n: int) -> np.ndarray:
    q = np.random.default_rng(0).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_rotation_from_quaternion_known_matrices() -> None:
    np.testing.assert_array_equal(rotation_from_quaternion([1, 0, 0, 0]), np.eye(3))
    # 90 degrees about z maps x to y.
    s = np.sqrt(0.5)
    np.testing.assert_allclose(rotation_from_quaternion([s, 0, 0, s]) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    # The forward camera: ego_from_cam has the camera axes as columns.
    expected = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
    np.testing.assert_allclose(rotation_from_quaternion(CAM_FRONT_Q), expected, atol=1e-15)


def test_rotation_matches_pyquaternion_and_round_trips() -> None:
    for q in _random_unit_quaternions(50):
        r = rotation_from_quaternion(q)
        assert r.dtype == np.float64
        np.testing.assert_allclose(r, Quaternion(q).rotation_matrix, atol=1e-15)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-14)
        back = quaternion_from_rotation(r)
        # q and -q are the same rotation; the inverse returns the one with w >= 0.
        np.testing.assert_allclose(back, q if q[0] >= 0 else -q, atol=1e-14)


NOT_UNIT = [[1.0, 0.0, 0.0, 1e-2], [1.0 + 2e-6, 0, 0, 0], [0.9, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0], [np.nan, 0, 0, 1]]


@pytest.mark.parametrize("q", NOT_UNIT)
def test_rotation_rejects_non_unit_quaternions(q: list[float]) -> None:
    with pytest.raises(CalibrationError):
        rotation_from_quaternion(q)


def test_rotation_accepts_norm_within_tolerance() -> None:
    r = rotation_from_quaternion([1.0 + 5e-7, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(r, np.eye(3), atol=1e-15)


def test_transform_points_and_inverse() -> None:
    s = np.sqrt(0.5)
    global_from_ego = transform_from(rotation_from_quaternion([s, 0, 0, s]), [1000.0, 2000.0, 3.0])
    ego_point = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    # Yaw 90 degrees: ego x points along global y.
    np.testing.assert_allclose(transform_points(global_from_ego, ego_point),
                               [[1000.0, 2001.0, 3.0], [998.0, 2000.0, 4.0]], atol=1e-12)
    ego_from_global = invert_transform(global_from_ego)
    np.testing.assert_allclose(ego_from_global @ global_from_ego, np.eye(4), atol=1e-12)
    np.testing.assert_array_equal(ego_from_global[3], [0, 0, 0, 1])
    np.testing.assert_allclose(ego_from_global, np.linalg.inv(global_from_ego), atol=1e-12)


def test_transform_points_keeps_float64_precision_far_from_origin() -> None:
    t = transform_from(np.eye(3), [1.0e4, -2.0e4, 0.0])
    p = np.array([[1e-5, 2e-5, 3e-5]])
    back = transform_points(invert_transform(t), transform_points(t, p))
    np.testing.assert_allclose(back, p, atol=1e-11)  # float32 would lose this entirely


def test_transform_points_rejects_column_points() -> None:
    with pytest.raises(ValueError):
        transform_points(np.eye(4), np.zeros((3, 5)))


def test_project_point_lands_on_known_pixel() -> None:
    # Camera 1.5 m up at the ego origin; LiDAR frame = ego frame.
    cam_from_lidar = invert_transform(transform_from(rotation_from_quaternion(CAM_FRONT_Q), [0.0, 0.0, 1.5]))
    points = np.array([
        [10.0, 0.0, 1.5],   # straight ahead -> principal point (50, 40)
        [10.0, -1.0, 1.5],  # 1 m right at 10 m -> u = 50 + 100 * 0.1
        [20.0, 0.0, 0.5],   # 1 m below at 20 m -> v = 40 + 100 * 0.05
        [-10.0, 0.0, 1.5],  # behind the camera
        [0.9, 0.0, 1.5],    # in front but closer than min_depth
        [10.0, 0.0, 5.5],   # above the image (v < 1)
    ])
    uv, depth, mask = project_to_image(cam_from_lidar, K, points, width=100, height=80)
    np.testing.assert_allclose(uv[:3], [[50.0, 40.0], [60.0, 40.0], [50.0, 45.0]], atol=1e-12)
    np.testing.assert_allclose(depth, [10.0, 10.0, 20.0, -10.0, 0.9, 10.0], atol=1e-12)
    np.testing.assert_array_equal(mask, [True, True, True, False, False, False])
    assert uv.dtype == np.float64 and depth.dtype == np.float64 and mask.dtype == bool


def test_project_margin_is_strict_as_in_the_devkit() -> None:
    # Points exactly on u = 1, u = W - 1, v = 1, v = H - 1 are dropped; just inside are kept.
    cam_from_lidar = np.eye(4)
    w, h = 100, 80
    pix = np.array([[1.0, 40.0], [99.0, 40.0], [50.0, 1.0], [50.0, 79.0], [1.001, 1.001], [98.999, 78.999]])
    z = 10.0
    points = np.column_stack([(pix[:, 0] - 50.0) * z / 100.0, (pix[:, 1] - 40.0) * z / 100.0, np.full(len(pix), z)])
    uv, _, mask = project_to_image(cam_from_lidar, K, points, width=w, height=h)
    np.testing.assert_allclose(uv, pix, atol=1e-9)
    np.testing.assert_array_equal(mask, [False, False, False, False, True, True])
    # min_depth is strict too.
    _, _, mask = project_to_image(cam_from_lidar, K, np.array([[0.0, 0.0, 2.0]]), w, h, min_depth=2.0)
    assert not mask[0]


def test_project_zero_depth_is_masked_without_warnings() -> None:
    with np.errstate(all="raise"):
        _, _, mask = project_to_image(np.eye(4), K, np.zeros((1, 3)), width=100, height=80)
    assert not mask[0]


def test_distorted_projection_matches_opencv() -> None:
    """With (k1, k2, p1, p2, k3) the projection is OpenCV's `projectPoints` (an independent implementation)."""
    import cv2

    distortion = np.array([-0.12, 0.03, 8e-4, -5e-4, 0.002])
    rng = np.random.default_rng(4)
    points = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), rng.uniform(4, 30, 200)])
    cam_from_lidar = transform_from(rotation_from_quaternion([0.99, 0.05, -0.08, 0.02] / np.linalg.norm([0.99, 0.05, -0.08, 0.02])),
                                    [0.3, -0.1, 0.2])
    uv, depth, mask = project_to_image(cam_from_lidar, K, points, 100, 80, distortion=distortion)
    rvec, _ = cv2.Rodrigues(cam_from_lidar[:3, :3])
    expected, _ = cv2.projectPoints(points, rvec, cam_from_lidar[:3, 3], K, distortion)
    np.testing.assert_allclose(uv, expected.reshape(-1, 2), atol=1e-8)
    inside = (expected[:, 0, 0] > 1) & (expected[:, 0, 0] < 99) & (expected[:, 0, 1] > 1) & (expected[:, 0, 1] < 79)
    np.testing.assert_array_equal(mask, inside & (depth > 1.0))
    # All-zero coefficients are the pinhole, bit for bit.
    plain = project_to_image(cam_from_lidar, K, points, 100, 80)
    zero = project_to_image(cam_from_lidar, K, points, 100, 80, distortion=np.zeros(5))
    for a, b in zip(plain, zero):
        np.testing.assert_array_equal(a, b)


def test_points_beyond_the_lens_fold_are_dropped() -> None:
    distortion = np.array([-0.3, 0.0, 0.0, 0.0, 0.0])  # r (1 - 0.3 r^2) grows until r = 1 / sqrt(0.9)
    limit = distortion_radius(distortion)
    np.testing.assert_allclose(limit, 1.0 / np.sqrt(0.9))
    assert distortion_radius(np.zeros(5)) == float("inf")
    # Far outside the field of view the polynomial folds back into the image; such points are not kept.
    far = np.array([[1.6 * 10.0, 0.0, 10.0], [0.5 * 10.0, 0.0, 10.0]])
    uv, _, mask = project_to_image(np.eye(4), K, far, 100, 80, distortion=distortion)
    assert 1 < uv[0, 0] < 99 and not mask[0]  # lands inside, but beyond the fold
    assert mask[1]

