"""The range-image conversion: each step against hand-computed values, and points round-tripping through
a range image and back within float32 precision (a hand-made image, then the synthetic download)."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.waymo.adapter import WaymoAdapter
from superflow.pipeline.datasets.waymo.options import WaymoOptions
from superflow.pipeline.datasets.waymo.range_image import (
    LaserCalibration,
    column_azimuths,
    range_image_points,
    rotation_from_rpy,
    row_inclinations,
)
from superflow.synth.transforms import rotation_x, rotation_y, rotation_z
from superflow.synth.waymo import SyntheticWaymo
from superflow.synth.waymo_scene import SECOND_RETURN_GAP_M

EPS32 = float(np.finfo(np.float32).eps)


def _calibration(yaw: float = 0.0, values: np.ndarray | None = None) -> LaserCalibration:
    extrinsic = np.eye(4)
    extrinsic[:3, :3] = rotation_z(yaw)
    extrinsic[:3, 3] = (1.0, -0.5, 2.0)
    return LaserCalibration(1, extrinsic, -0.2, 0.2, values)


def test_inclinations_uniform_and_stored_are_reversed() -> None:
    np.testing.assert_allclose(row_inclinations(_calibration(), 4, where="x"), [0.15, 0.05, -0.05, -0.15])
    stored = np.array([-0.3, -0.1, 0.0, 0.25])
    np.testing.assert_array_equal(row_inclinations(_calibration(values=stored), 4, where="x"), stored[::-1])
    with pytest.raises(DataFileError, match=r"frame 7: the range image has 5 rows but .* stores 4 beam inclinations"):
        row_inclinations(_calibration(values=stored), 5, where="frame 7")


def test_azimuths_start_behind_turn_clockwise_and_undo_the_mount_yaw() -> None:
    np.testing.assert_allclose(column_azimuths(np.eye(4), 4), [3 * np.pi / 4, np.pi / 4, -np.pi / 4, -3 * np.pi / 4])
    yawed = _calibration(yaw=0.4).vehicle_from_lidar
    np.testing.assert_allclose(column_azimuths(yawed, 4), np.array([3, 1, -1, -3]) * np.pi / 4 - 0.4)


def test_rotation_from_rpy_is_z_y_x() -> None:
    roll, pitch, yaw = 0.1, -0.2, 2.5
    expected = rotation_z(yaw) @ rotation_y(pitch) @ rotation_x(roll)
    np.testing.assert_allclose(rotation_from_rpy(np.array(roll), np.array(pitch), np.array(yaw)), expected, atol=1e-15)


def _pixel_direction(row: int, col: int, height: int, width: int, calibration: LaserCalibration) -> np.ndarray:
    """The unit ray of a pixel in the LiDAR frame, from the format's facts (not the module's functions)."""
    inclination = calibration.inclination_min + (height - row - 0.5) / height * (
        calibration.inclination_max - calibration.inclination_min)
    yaw = np.arctan2(calibration.vehicle_from_lidar[1, 0], calibration.vehicle_from_lidar[0, 0])
    azimuth = np.pi - (2 * col + 1) * np.pi / width - yaw
    return np.array([np.cos(inclination) * np.cos(azimuth), np.cos(inclination) * np.sin(azimuth), np.sin(inclination)])


def test_hand_made_image_round_trips_with_pixel_poses() -> None:
    height, width = 3, 8
    calibration = _calibration(yaw=1.1)
    image = np.zeros((height, width, 4), np.float32)
    pose = np.zeros((height, width, 6), np.float32)
    frame = np.eye(4)
    frame[:3, :3], frame[:3, 3] = rotation_z(0.7), (1200.0, -850.0, 12.0)
    expected = []
    for row, col, rng in ((0, 1, 12.5), (1, 6, 40.25), (2, 3, 3.0)):
        image[row, col] = (rng, 0.3 * row, 0.1 * col, -1.0)
        roll, pitch, yaw, x, y, z = 0.01 * col, -0.02, 0.7 + 0.003 * col, 1200.0 + 0.1 * col, -850.0, 12.0
        pose[row, col] = (roll, pitch, yaw, x, y, z)
        vehicle = calibration.vehicle_from_lidar[:3, :3] @ (rng * _pixel_direction(row, col, height, width, calibration))
        vehicle += calibration.vehicle_from_lidar[:3, 3]
        p = pose[row, col].astype(np.float64)
        world = rotation_z(p[2]) @ rotation_y(p[1]) @ rotation_x(p[0]) @ vehicle + p[3:]
        expected.append(frame[:3, :3].T @ (world - frame[:3, 3]))
    points = range_image_points(image, calibration, pixel_pose=pose, world_from_vehicle=frame)
    assert points.row.tolist() == [0, 1, 2] and points.column.tolist() == [1, 6, 3]  # row-major order
    np.testing.assert_allclose(points.xyz, np.array(expected), rtol=0, atol=4 * EPS32 * 50.0)
    np.testing.assert_allclose(points.intensity, np.float32([0.0, 0.3, 0.6]))
    np.testing.assert_allclose(points.elongation, np.float32([0.1, 0.6, 0.3]))
    with pytest.raises(DataFileError, match=r"lidar_pose image is \[3, 7\] pixels but the range image \[3, 8\]"):
        range_image_points(image, calibration, pixel_pose=pose[:, :7], world_from_vehicle=frame, where="f")


def _tolerance(synthetic: SyntheticWaymo, token: str, truth: np.ndarray) -> float:
    """float32 precision of the stored range and pose and of the output: a few eps of the magnitudes."""
    world = float(np.abs(synthetic.frame_poses[token][:3, 3]).max())
    return 8 * EPS32 * (world + float(np.abs(truth).max(initial=0.0)) + 80.0)


def test_every_synthetic_pixel_round_trips(synthetic_waymo: SyntheticWaymo) -> None:
    """Each frame's points, all five LiDARs and both returns, are the true points of the written pixels."""
    options = WaymoOptions(returns=(1, 2), lidars=("TOP", "FRONT", "SIDE_LEFT", "SIDE_RIGHT", "REAR"))
    adapter = WaymoAdapter(synthetic_waymo.root, options=options)
    checked = 0
    for scene in adapter.scenes():
        for token in scene.sample_tokens:
            cloud = adapter.points(token)
            truth = synthetic_waymo.truth[token]
            order = [(laser, ret) for laser in (1, 2, 3, 4, 5) for ret in (1, 2)]
            expected = np.concatenate([truth[key] for key in order])
            assert cloud.xyz.shape == expected.shape, token
            error = np.abs(cloud.xyz.astype(np.float64) - expected).max()
            assert error <= _tolerance(synthetic_waymo, token, expected), (token, error)
            assert cloud.xyz.dtype == np.float32
            counts = [len(truth[key]) for key in order]
            np.testing.assert_array_equal(cloud.laser, np.repeat([k[0] for k in order], counts))
            np.testing.assert_array_equal(cloud.ret, np.repeat([k[1] for k in order], counts))
            checked += 1
    assert checked == sum(len(v) for v in synthetic_waymo.segments.values()) * 10


def test_returns_are_selectable(synthetic_waymo: SyntheticWaymo) -> None:
    token = next(iter(synthetic_waymo.truth))
    first = WaymoAdapter(synthetic_waymo.root, options=WaymoOptions(returns=(1,))).points(token)
    second = WaymoAdapter(synthetic_waymo.root, options=WaymoOptions(returns=(2,))).points(token)
    truth = synthetic_waymo.truth[token]
    assert len(first) == len(truth[(1, 1)]) and len(second) == len(truth[(1, 2)]) > 0
    assert set(first.ret.tolist()) == {1} and set(second.ret.tolist()) == {2}
    # The writer puts a second return SECOND_RETURN_GAP_M behind its pixel's first one, on the same ray.
    pixel = {(int(r), int(c)): i for i, (r, c) in enumerate(zip(first.ring, first.column))}
    partner = np.array([pixel[(int(r), int(c))] for r, c in zip(second.ring, second.column)])
    gap = np.linalg.norm(second.xyz.astype(np.float64) - first.xyz[partner], axis=1)
    np.testing.assert_allclose(gap, SECOND_RETURN_GAP_M, atol=1e-4)
