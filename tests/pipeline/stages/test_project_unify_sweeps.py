"""Known-answer tests for the pure cores of the `project`, `unify`, `sweeps` and `calibrate` stages."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.projection import CameraGeometry, point_pixel_pairs
from superflow.pipeline.base.records import LidarScan, SweepCloud
from superflow.pipeline.stages.neighbours import temporal_neighbours
from superflow.pipeline.stages.sweeps import dense_cloud
from superflow.pipeline.stages.unify import assign_superpoints, point_counts, segment_superpixels, superpixel_table
from superflow.pipeline.superpixels.result import result_from_labels
from superflow.schemas.errors import ConfigError

W, H = 40, 20
K = np.array([[10.0, 0.0, 20.0], [0.0, 10.0, 10.0], [0.0, 0.0, 1.0]])
# Camera frame z forward, x right, y down; LiDAR frame x forward, y left, z up.
CAM_FROM_LIDAR_FRONT = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
# A second camera looking the same way: every point it sees, the first sees too.
CAMERAS = [CameraGeometry(CAM_FROM_LIDAR_FRONT, K, W, H), CameraGeometry(CAM_FROM_LIDAR_FRONT, K, W, H)]


def _cloud(*xyz: tuple[float, float, float]) -> np.ndarray:
    return np.array(xyz, dtype=np.float64)


def _scan(points: np.ndarray) -> LidarScan:
    """A keyframe scan of (N, 5) x, y, z, intensity, ring rows."""
    n = points.shape[0]
    return LidarScan(points[:, :3], points[:, 3], points[:, 4].astype(np.uint8), np.zeros(n, np.uint8))


def _sweep(points: np.ndarray, lidar_from_sweep: np.ndarray, lag_s: float) -> SweepCloud:
    return SweepCloud(points[:, :3], points[:, 3], lidar_from_sweep, lag_s)


def test_segment_ids_are_classes_or_offset_segments() -> None:
    left = np.zeros((H, W), np.int32)
    left[:, W // 2 :] = 1
    classes = np.where(left == 1, 4, 11).astype(np.int16)
    results = [result_from_labels(left, classes), result_from_labels(np.zeros((H, W), np.int32), np.full((H, W), 7, np.int16))]
    semantic = segment_superpixels(results, superpixel_table(results, semantic=True, num_classes=17))
    assert [ids.tolist() for ids in semantic] == [[11, 4], [7]]
    agnostic = segment_superpixels(results, superpixel_table(results, semantic=False))
    assert [ids.tolist() for ids in agnostic] == [[0, 1], [2]] and agnostic[0].dtype == np.int32


def test_a_point_lands_on_its_known_pixel_and_points_behind_are_dropped() -> None:
    # x=5 ahead, y=-1 (right) -> u = 10 * (1/5) + 20 = 22; z=+0.5 (up) -> v = 10 * (-0.5/5) + 10 = 9.
    pts = _cloud((5.0, -1.0, 0.5), (-5.0, 0.0, 0.0), (0.5, 0.0, 0.0), (5.0, -20.0, 0.0))
    pairs = point_pixel_pairs(pts, CAMERAS[:1])
    assert pairs.point_index.tolist() == [0]  # behind, too close (depth 0.5 m) and off-image are dropped
    np.testing.assert_allclose(pairs.uv[0], [22.0, 9.0], atol=1e-5)
    assert pairs.uv.dtype == np.float32 and pairs.camera.dtype == np.uint8 and pairs.num_points == 4


def test_slic_ids_are_offset_per_camera() -> None:
    left = np.zeros((H, W), np.int32)
    left[:, W // 2 :] = 1
    results = [result_from_labels(left), result_from_labels(np.zeros((H, W), np.int32))]
    table = superpixel_table(results, semantic=False)
    assert table.image_offsets.tolist() == [0, 2, 3]
    assert table.camera.tolist() == [0, 0, 1]
    assert table.pixel_count.tolist() == [H * W // 2, H * W // 2, H * W]


def test_a_point_seen_twice_takes_the_largest_instance_and_unseen_points_get_minus_one() -> None:
    # Camera 0: pixel column 22 is in a small instance of class 4 (car); camera 1: a big instance of
    # class 11 (road). The point seen by both takes class 11, the larger instance's class.
    small = np.zeros((H, W), np.int32)
    small[:, 21:24] = 1
    cls0 = np.where(small == 1, 4, 11).astype(np.int16)
    cls1 = np.full((H, W), 11, np.int16)
    results = [result_from_labels(small, cls0), result_from_labels(np.zeros((H, W), np.int32), cls1)]
    table = superpixel_table(results, semantic=True, num_classes=17)
    pts = _cloud((5.0, -1.0, 0.5), (-5.0, 0.0, 0.0))
    pairs = point_pixel_pairs(pts, CAMERAS)
    ids = assign_superpoints(2, pairs, results, table)
    assert ids.tolist() == [11, -1]
    assert point_counts(ids, len(table)).tolist() == [0] * 11 + [1] + [0] * 5
    assert table.pixel_count[4] == 3 * H and table.pixel_count[11] == 2 * H * W - 3 * H


def test_ties_go_to_the_first_camera() -> None:
    a = np.zeros((H, W), np.int32)
    results = [result_from_labels(a), result_from_labels(a)]
    table = superpixel_table(results, semantic=False)
    pairs = point_pixel_pairs(_cloud((5.0, -1.0, 0.5)), CAMERAS)
    assert assign_superpoints(1, pairs, results, table).tolist() == [0]  # camera 1's id would be 1


def test_zero_ego_motion_leaves_a_sweep_unchanged_and_the_keyframe_comes_first() -> None:
    key = np.array([[5.0, -1.0, 0.5, 0.3, 1.0]], dtype=np.float32)
    sweep = np.array([[5.0, -1.0, 0.5, 0.7, 2.0], [6.0, 0.0, 0.0, 0.1, 3.0]], dtype=np.float32)
    results = [result_from_labels(np.zeros((H, W), np.int32))]
    ids = segment_superpixels(results, superpixel_table(results, semantic=False))
    dense = dense_cloud(_scan(key), [_sweep(sweep, np.eye(4), 0.05)], CAMERAS[:1], results, ids)
    np.testing.assert_array_equal(dense.xyz, np.concatenate([key[:, :3], sweep[:, :3]]))
    assert dense.time_lag_s.tolist() == pytest.approx([0.0, 0.05, 0.05])
    assert dense.intensity.tolist() == pytest.approx([0.3, 0.7, 0.1])
    assert dense.superpoint.tolist() == [0, 0, 0]


def test_a_sweep_is_motion_compensated() -> None:
    # The ego moved 1 m forward between the sweep and the keyframe: a sweep point 6 m ahead is 5 m ahead now.
    lidar_from_sweep = np.eye(4)
    lidar_from_sweep[0, 3] = -1.0
    key = np.zeros((0, 5), np.float32)
    sweep = np.array([[6.0, 0.0, 0.0, 0.5, 0.0]], dtype=np.float32)
    results = [result_from_labels(np.zeros((H, W), np.int32))]
    dense = dense_cloud(_scan(key), [_sweep(sweep, lidar_from_sweep, 0.1)], CAMERAS[:1], results,
                        segment_superpixels(results, superpixel_table(results, semantic=False)))
    np.testing.assert_allclose(dense.xyz, [[5.0, 0.0, 0.0]])


def test_temporal_neighbours_at_half_a_second() -> None:
    t = np.array([0, 500_000, 1_000_000, 1_500_000, 3_000_000], dtype=np.int64)
    prev, nxt = temporal_neighbours(t, 0.5)
    assert prev.tolist() == [-1, 0, 1, 2, -1]
    assert nxt.tolist() == [1, 2, 3, -1, -1]
    prev2, nxt2 = temporal_neighbours(t, 1.0)
    assert prev2.tolist() == [-1, -1, 0, 1, -1]
    assert nxt2.tolist() == [2, 3, -1, -1, -1]
    with pytest.raises(ConfigError):
        temporal_neighbours(t, 0.0)


def test_without_view_consistency_semantic_superpixels_stay_per_camera_instances() -> None:
    small = np.zeros((H, W), np.int32)
    small[:, 21:24] = 1
    cls0 = np.where(small == 1, 4, 11).astype(np.int16)
    results = [result_from_labels(small, cls0), result_from_labels(np.zeros((H, W), np.int32), np.full((H, W), 11, np.int16))]
    table = superpixel_table(results, semantic=True, num_classes=17, view_consistency=False)
    assert not table.semantic
    assert table.camera.tolist() == [0, 0, 1]
    assert table.class_id.tolist() == [11, 4, 11]
    pairs = point_pixel_pairs(_cloud((5.0, -1.0, 0.5)), CAMERAS)
    # The largest instance is camera 1's whole-image road segment: sample id 2.
    assert assign_superpoints(1, pairs, results, table).tolist() == [2]
