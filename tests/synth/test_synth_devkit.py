"""The official nuScenes devkit loads the tiny synthetic world and its main readers work on it."""

from __future__ import annotations

import numpy as np
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.data_classes import LidarPointCloud

CHANNELS = {"LIDAR_TOP", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT"}


def test_devkit_loads_tables_and_sample_data(tiny_world) -> None:
    nusc = NuScenes(tiny_world.version, str(tiny_world.dataroot), verbose=False)
    assert len(nusc.scene) == 1 and len(nusc.sample) == 5
    sample = nusc.sample[2]
    assert set(sample["data"]) == CHANNELS
    path, boxes, intrinsics = nusc.get_sample_data(sample["data"]["CAM_FRONT"])
    assert path.endswith(".jpg") and intrinsics.shape == (3, 3)
    assert len(sample["anns"]) > 0


def test_multisweep_aggregates_ten_sweeps(tiny_world) -> None:
    nusc = NuScenes(tiny_world.version, str(tiny_world.dataroot), verbose=False)
    points, times = LidarPointCloud.from_file_multisweep(nusc, nusc.sample[1], "LIDAR_TOP", "LIDAR_TOP", nsweeps=10)
    # Sweeps are 50 ms apart, so the time lags are 0, 0.05, ..., 0.45 s.
    np.testing.assert_allclose(np.unique(np.round(times, 3)), np.arange(10) * 0.05, atol=1e-3)
    assert points.points.shape[0] == 4 and points.points.shape[1] > 10 * 1000
