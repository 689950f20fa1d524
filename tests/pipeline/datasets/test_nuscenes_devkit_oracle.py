"""Our reader against the official nuScenes devkit, on the hand-made world and on the synthetic world.

The devkit is the oracle only here; library code never imports it. Its `map_pointcloud_to_image`
rounds every step to float32 (the points array is float32), which costs ~1e-4 m at global
coordinates in the thousands, so the projection oracle replays its chain step by step with the
devkit's own pyquaternion rotations on float64 points.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("nuscenes")
from nuscenes.nuscenes import NuScenes  # noqa: E402
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402
from nuscenes.utils.geometry_utils import view_points  # noqa: E402
from pyquaternion import Quaternion  # noqa: E402

from superflow.pipeline.datasets.nuscenes.io import read_points  # noqa: E402
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader, multisweep_points  # noqa: E402
from superflow.pipeline.base.geometry import project_to_image  # noqa: E402

N_SWEEPS = 3
MAX_SAMPLES = 6  # per world, to keep the test fast


@dataclass(frozen=True)
class World:
    name: str
    dataroot: Path
    version: str


@pytest.fixture(scope="module", params=["handmade", "tiny_world"])
def world(request: pytest.FixtureRequest) -> World:
    if request.param == "handmade":
        w = request.getfixturevalue("handmade_world")
    else:
        try:
            w = request.getfixturevalue("tiny_world")
        except pytest.FixtureLookupError:
            pytest.skip("the session fixture tiny_world (tests/conftest.py) does not exist yet")
    return World(request.param, Path(w.dataroot), w.version)


@pytest.fixture(scope="module")
def nusc(world: World) -> NuScenes:
    return NuScenes(version=world.version, dataroot=str(world.dataroot), verbose=False)


def _devkit_chain_float64(nusc: NuScenes, lidar_token: str, cam_token: str, min_dist: float = 1.0):
    """`NuScenesExplorer.map_pointcloud_to_image`'s five steps, on float64 points."""
    cam = nusc.get("sample_data", cam_token)
    pointsensor = nusc.get("sample_data", lidar_token)
    pc = LidarPointCloud.from_file(os.path.join(nusc.dataroot, pointsensor["filename"]))
    points = pc.points[:3, :].astype(np.float64)
    # First step: sensor -> ego at the sweep time.
    cs = nusc.get("calibrated_sensor", pointsensor["calibrated_sensor_token"])
    points = Quaternion(cs["rotation"]).rotation_matrix @ points + np.array(cs["translation"])[:, None]
    # Second step: ego -> global.
    pose = nusc.get("ego_pose", pointsensor["ego_pose_token"])
    points = Quaternion(pose["rotation"]).rotation_matrix @ points + np.array(pose["translation"])[:, None]
    # Third step: global -> ego at the image time.
    pose = nusc.get("ego_pose", cam["ego_pose_token"])
    points = Quaternion(pose["rotation"]).rotation_matrix.T @ (points - np.array(pose["translation"])[:, None])
    # Fourth step: ego -> camera.
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    points = Quaternion(cs["rotation"]).rotation_matrix.T @ (points - np.array(cs["translation"])[:, None])
    # Fifth step: the picture, and the devkit's keep rule with the decoded image's size.
    depths = points[2, :]
    uv = view_points(points, np.array(cs["camera_intrinsic"]), normalize=True)
    width, height = Image.open(os.path.join(nusc.dataroot, cam["filename"])).size
    mask = (depths > min_dist) & (uv[0] > 1) & (uv[0] < width - 1) & (uv[1] > 1) & (uv[1] < height - 1)
    return uv[:2].T, depths, mask


def _sample_tokens(nusc: NuScenes) -> list[str]:
    return [s["token"] for s in nusc.sample[:MAX_SAMPLES]]


def test_projection_matches_devkit_chain(world: World, nusc: NuScenes) -> None:
    reader = NuScenesReader(world.dataroot, world.version)
    n_compared = 0
    for token in _sample_tokens(nusc):
        record = reader.keyframe(token)
        points = read_points(record.lidar_path)[:, :3]
        data = nusc.get("sample", token)["data"]
        cameras = {ch for ch, sd in data.items() if nusc.get("sample_data", sd)["sensor_modality"] == "camera"}
        assert {c.channel for c in record.cameras} == cameras
        for cam in record.cameras:
            uv, depth, mask = project_to_image(cam.cam_from_lidar, cam.intrinsics, points, cam.width, cam.height)
            uv_ref, depth_ref, mask_ref = _devkit_chain_float64(nusc, record.lidar_token, cam.sample_data_token)
            where = f"{world.name} {token} {cam.channel}"
            np.testing.assert_array_equal(mask, mask_ref, err_msg=f"{where}: kept points differ")
            err = np.abs(uv[mask] - uv_ref[mask_ref]).max(initial=0.0)
            assert err < 1e-3, f"{where}: max pixel error {err:.2e}"
            np.testing.assert_allclose(depth, depth_ref, atol=1e-6)
            n_compared += int(mask.sum())
    assert n_compared > 0, f"no point of {world.name} landed in any camera; the comparison tested nothing"


@pytest.mark.parametrize("min_distance", [0.0, 1.0])
def test_multisweep_matches_devkit(world: World, nusc: NuScenes, min_distance: float) -> None:
    reader = NuScenesReader(world.dataroot, world.version, n_sweeps=N_SWEEPS)
    n_with_sweeps = 0
    for token in _sample_tokens(nusc):
        record = reader.keyframe(token)
        ours, lag = multisweep_points(record, min_distance=min_distance)
        ref_pc, ref_times = LidarPointCloud.from_file_multisweep(
            nusc, nusc.get("sample", token), "LIDAR_TOP", "LIDAR_TOP", nsweeps=N_SWEEPS + 1, min_distance=min_distance
        )
        # Same order: keyframe first, then the sweeps nearest first.
        assert ours.shape == (ref_pc.points.shape[1], 3), f"{world.name} {token}: point counts differ"
        err = np.abs(ours - ref_pc.points[:3].T).max()
        assert err < 1e-4, f"{world.name} {token}: max multi-sweep error {err:.2e} m"
        np.testing.assert_allclose(lag, ref_times[0], atol=1e-6)
        n_with_sweeps += bool(record.sweeps)
    assert n_with_sweeps > 0


def test_labels16_match_devkit_class_mapper(world: World, nusc: NuScenes) -> None:
    from nuscenes.eval.lidarseg.utils import LidarsegClassMapper

    mapper = LidarsegClassMapper(nusc)
    reader = NuScenesReader(world.dataroot, world.version)
    raw = np.array(sorted(mapper.fine_idx_2_coarse_idx_mapping), dtype=np.uint8)
    expected = np.array([mapper.fine_idx_2_coarse_idx_mapping[i] for i in raw.tolist()], dtype=np.uint8)
    np.testing.assert_array_equal(reader.labels16(raw), expected)
