"""Facts about the tiny world's files: point format, labels, timestamps, images and ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from superflow.synth.ground_truth import load_camera_gt, load_lidar_instances, load_tracks
from superflow.synth.categories import CATEGORY_NAMES
from superflow.synth.rig import CAMERA_CHANNELS


def _table(world, name: str) -> list[dict]:
    return json.loads((world.dataroot / world.version / f"{name}.json").read_text())


@pytest.fixture(scope="module")
def tables(tiny_world) -> dict[str, list[dict]]:
    names = ("sample", "sample_data", "calibrated_sensor", "sensor", "category", "lidarseg", "ego_pose", "instance",
             "sample_annotation", "scene")
    return {name: _table(tiny_world, name) for name in names}


def _lidar_records(tables: dict[str, list[dict]]) -> list[dict]:
    return sorted((r for r in tables["sample_data"] if r["filename"].endswith(".pcd.bin")), key=lambda r: r["timestamp"])


def test_category_table_has_the_32_lidarseg_classes(tables) -> None:
    assert [(c["index"], c["name"]) for c in tables["category"]] == list(enumerate(CATEGORY_NAMES))


def test_sweeps_are_20hz_with_a_keyframe_every_tenth(tiny_world, tables) -> None:
    lidar = _lidar_records(tables)
    assert len(lidar) == 9 + 10 * 4 + 1
    assert set(np.diff([r["timestamp"] for r in lidar])) == {50_000}
    keys = [i for i, r in enumerate(lidar) if r["is_key_frame"]]
    assert keys == [9, 19, 29, 39, 49]
    for i, record in enumerate(lidar):
        assert record["filename"].startswith("samples/LIDAR_TOP/" if i in keys else "sweeps/LIDAR_TOP/")
        assert record["fileformat"] == "pcd" and (tiny_world.dataroot / record["filename"]).is_file()
    assert lidar[0]["prev"] == "" and lidar[-1]["next"] == "" and lidar[1]["prev"] == lidar[0]["token"]


def test_points_are_float32_xyz_intensity_ring_in_the_lidar_frame(tiny_world, tables) -> None:
    record = next(r for r in _lidar_records(tables) if r["is_key_frame"])
    raw = (tiny_world.dataroot / record["filename"]).read_bytes()
    assert len(raw) % 20 == 0
    points = np.frombuffer(raw, dtype=np.float32).reshape(-1, 5)
    # tiny: 32 rings x 180 azimuths = 5760 rays; the sky and far rays give no return.
    assert 3000 < len(points) <= 5760
    ring = points[:, 4]
    np.testing.assert_array_equal(ring, np.round(ring))
    assert ring.min() >= 0 and ring.max() <= 31 and len(np.unique(ring)) > 20
    assert points[:, 3].min() >= 0 and points[:, 3].max() <= 255
    ranges = np.linalg.norm(points[:, :3], axis=1)
    assert ranges.max() <= 80.2
    # The LiDAR sits 1.84 m above flat ground, so ground returns have z close to -1.84 in its frame.
    labels = np.fromfile(tiny_world.dataroot / f"lidarseg/{tiny_world.version}/{record['token']}_lidarseg.bin", dtype=np.uint8)
    road = labels == CATEGORY_NAMES.index("flat.driveable_surface")
    assert abs(np.median(points[road & (ranges < 15), 2]) + 1.84) < 0.1


def test_lidarseg_labels_match_points_and_cover_several_classes(tiny_world, tables) -> None:
    assert len(tables["lidarseg"]) == 5
    seen: set[int] = set()
    for record in tables["lidarseg"]:
        sd = next(r for r in tables["sample_data"] if r["token"] == record["sample_data_token"])
        assert record["token"] == sd["token"] and sd["is_key_frame"]
        labels = np.fromfile(tiny_world.dataroot / record["filename"], dtype=np.uint8)
        n_points = (tiny_world.dataroot / sd["filename"]).stat().st_size // 20
        assert len(labels) == n_points and labels.max() <= 31
        assert len(load_lidar_instances(tiny_world.dataroot, tiny_world.version, sd["token"])) == n_points
        seen |= set(np.unique(labels).tolist())
    names = {CATEGORY_NAMES[i] for i in seen}
    assert {"flat.driveable_surface", "flat.sidewalk", "static.manmade", "vehicle.car"} <= names
    assert len(seen) >= 8


def test_cameras_have_their_own_timestamps_and_poses(tables) -> None:
    by_token = {r["token"]: r for r in tables["sample_data"]}
    poses = {r["token"]: r for r in tables["ego_pose"]}
    sample = tables["sample"][1]
    cams = [r for r in tables["sample_data"] if r["sample_token"] == sample["token"] and r["fileformat"] == "jpg"]
    assert sorted(r["filename"].split("/")[1] for r in cams) == sorted(CAMERA_CHANNELS)
    lidar_ts = sample["timestamp"]
    offsets = sorted(r["timestamp"] - lidar_ts for r in cams)
    # Triggered as the spinning LiDAR crosses each camera: 0..50 ms before the LiDAR keyframe, all distinct.
    assert all(-50_000 < o < 0 for o in offsets) and len(set(offsets)) == 6 and offsets[0] < -30_000
    lidar_pose = poses[by_token[next(r["token"] for r in tables["sample_data"]
                                     if r["sample_token"] == sample["token"] and r["is_key_frame"]
                                     and r["fileformat"] == "pcd")]["ego_pose_token"]]
    for cam in cams:
        assert cam["ego_pose_token"] != lidar_pose["token"]
        assert poses[cam["ego_pose_token"]]["timestamp"] == cam["timestamp"]
        # The ego moves at several m/s, so tens of ms apart the poses differ by centimetres to decimetres.
        shift = np.linalg.norm(np.subtract(poses[cam["ego_pose_token"]]["translation"], lidar_pose["translation"]))
        assert 0.0 < shift < 1.0


def test_images_and_ground_truth_have_the_image_size(tiny_world, tables) -> None:
    cam = next(r for r in tables["sample_data"] if r["fileformat"] == "jpg")
    image = cv2.imread(str(tiny_world.dataroot / cam["filename"]))
    assert image.shape == (cam["height"], cam["width"], 3) == (108, 192, 3)
    truth = load_camera_gt(tiny_world.dataroot, tiny_world.version, cam["token"])
    assert truth.raw_class.shape == truth.instance.shape == truth.depth_m.shape == (108, 192)
    assert truth.raw_class.max() <= 31 and truth.depth_m.max() > 10.0
    # Pixels showing an object carry its id; the ground and sky carry 0.
    ground = np.isin(truth.raw_class, [24, 25, 26, 27, 0])
    assert (truth.instance[ground] == 0).all() and (truth.instance[~ground] > 0).all()


def test_front_camera_sees_the_road_at_the_analytic_ground_depth(tiny_world, tables) -> None:
    calib = {r["token"]: r for r in tables["calibrated_sensor"]}
    poses = {r["token"]: r for r in tables["ego_pose"]}
    sensors = {r["token"]: r["channel"] for r in tables["sensor"]}
    cam = next(r for r in tables["sample_data"] if r["fileformat"] == "jpg"
               and sensors[calib[r["calibrated_sensor_token"]]["sensor_token"]] == "CAM_FRONT")
    from pyquaternion import Quaternion

    cs, pose = calib[cam["calibrated_sensor_token"]], poses[cam["ego_pose_token"]]
    global_from_cam = np.eye(4)
    global_from_cam[:3, :3] = Quaternion(pose["rotation"]).rotation_matrix @ Quaternion(cs["rotation"]).rotation_matrix
    global_from_cam[:3, 3] = Quaternion(pose["rotation"]).rotation_matrix @ cs["translation"] + pose["translation"]
    k = np.array(cs["camera_intrinsic"])
    row, col = cam["height"] - 1, cam["width"] // 2
    ray = np.linalg.inv(k) @ [col + 0.5, row + 0.5, 1.0]  # camera z = 1
    direction = global_from_cam[:3, :3] @ ray
    depth = -global_from_cam[2, 3] / direction[2]
    truth = load_camera_gt(tiny_world.dataroot, tiny_world.version, cam["token"])
    assert CATEGORY_NAMES[truth.raw_class[row, col]] == "flat.driveable_surface"
    assert abs(truth.depth_m[row, col] - depth) < 0.01


def test_tracks_describe_every_object_and_annotated_instances(tiny_world, tables) -> None:
    tracks = load_tracks(tiny_world.dataroot, tiny_world.version)
    objects = tracks["scenes"][0]["objects"]
    assert [o["object_id"] for o in objects] == list(range(1, len(objects) + 1))
    instance_tokens = {r["token"] for r in tables["instance"]}
    assert {o["instance_token"] for o in objects if o["instance_token"]} == instance_tokens
    assert any(o["moving"] for o in objects) and all(len(o["poses"]) == 5 for o in objects)
    # A moving object's keyframe poses follow its annotations exactly.
    ann_by_instance = {}
    for ann in tables["sample_annotation"]:
        ann_by_instance.setdefault(ann["instance_token"], []).append(ann)
    mover = next(o for o in objects if o["moving"] and o["instance_token"])
    ann = ann_by_instance[mover["instance_token"]][0]
    pose = next(p for p in mover["poses"] if p["sample_token"] == ann["sample_token"])
    np.testing.assert_allclose(ann["translation"][:2], pose["translation"][:2], atol=1e-9)
    np.testing.assert_allclose(ann["translation"][2], pose["translation"][2] + mover["size_lwh"][2] / 2, atol=1e-9)
