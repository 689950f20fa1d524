"""LiDAR labels agree with the rendered camera classes when projected with the devkit's chain."""

from __future__ import annotations

import numpy as np
from nuscenes.nuscenes import NuScenes
from nuscenes.utils.data_classes import LidarPointCloud
from pyquaternion import Quaternion

from superflow.synth.ground_truth import load_camera_gt
from superflow.synth.categories import RAW_TO_16
from superflow.synth.rig import CAMERA_CHANNELS


def _project(nusc: NuScenes, lidar: dict, cam: dict, points: np.ndarray) -> np.ndarray:
    """Devkit `map_pointcloud_to_image` chain: lidar -> ego(lidar t) -> global -> ego(cam t) -> camera; (3, N)."""
    pc = LidarPointCloud(points.copy())
    cs = nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"])
    pc.rotate(Quaternion(cs["rotation"]).rotation_matrix)
    pc.translate(np.array(cs["translation"]))
    pose = nusc.get("ego_pose", lidar["ego_pose_token"])
    pc.rotate(Quaternion(pose["rotation"]).rotation_matrix)
    pc.translate(np.array(pose["translation"]))
    pose = nusc.get("ego_pose", cam["ego_pose_token"])
    pc.translate(-np.array(pose["translation"]))
    pc.rotate(Quaternion(pose["rotation"]).rotation_matrix.T)
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    pc.translate(-np.array(cs["translation"]))
    pc.rotate(Quaternion(cs["rotation"]).rotation_matrix.T)
    return pc.points[:3]


def test_projected_lidar_labels_match_pixel_classes(tiny_world) -> None:
    nusc = NuScenes(tiny_world.version, str(tiny_world.dataroot), verbose=False)
    agree = total = 0
    for sample in nusc.sample:
        lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        points = LidarPointCloud.from_file(str(tiny_world.dataroot / lidar["filename"])).points
        labels = np.fromfile(tiny_world.dataroot / nusc.get("lidarseg", lidar["token"])["filename"], dtype=np.uint8)
        for channel in CAMERA_CHANNELS:
            cam = nusc.get("sample_data", sample["data"][channel])
            xyz = _project(nusc, lidar, cam, points)
            k = np.array(nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])["camera_intrinsic"])
            depth = xyz[2]
            with np.errstate(divide="ignore", invalid="ignore"):
                u, v = k[0, 0] * xyz[0] / depth + k[0, 2], k[1, 1] * xyz[1] / depth + k[1, 2]
            keep = (depth > 1.0) & (u > 1) & (u < cam["width"] - 1) & (v > 1) & (v < cam["height"] - 1)
            truth = load_camera_gt(tiny_world.dataroot, tiny_world.version, cam["token"]).raw_class
            pixel = RAW_TO_16[truth[np.floor(v[keep]).astype(int), np.floor(u[keep]).astype(int)]]
            agree += int((pixel == RAW_TO_16[labels[keep]]).sum())
            total += int(keep.sum())
    assert total > 10_000
    # Measured 0.971 on this world (0.963..0.973 over seeds 0..7 at this size); parallax and the cameras'
    # earlier trigger times account for the rest.
    assert agree / total >= 0.95
