"""A hand-made nuScenes-format dataroot: one scene, two keyframes, two sweeps, two cameras.

Layout of the LiDAR chain (prev <- next): sweep0 <- key0 <- sweep1 <- key1. Ego poses sit a thousand
metres from the global origin and turn over time, so a float32 round trip through global coordinates
would show. The tables are complete enough for the devkit's `NuScenes(...)` to load them, which makes
the devkit an oracle for this world too. The fixture builder uses pyquaternion, never our geometry.

Known answer: the first point of key0's cloud is placed, through the devkit's own chain, at camera
depth 10 m on CAM_FRONT's principal point, so it must project to (CX, CY).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pytest
from pyquaternion import Quaternion

# The synthetic RELLIS-3D, SynLiDAR, DAPS-3D and Synth4D datasets (session-wide, read-only).
from tests.pipeline.datasets.scan_folder_fixtures import daps3d, rellis3d, synlidar, synth4d  # noqa: E402, F401

VERSION = "v1.0-handmade"
W, H, FX, CX, CY = 64, 48, 40.0, 32.0, 24.0
N_POINTS = 300
T0 = 1_533_151_603_547_590  # a real-looking nuScenes timestamp (microseconds)
CAM_OFFSET_US = {"CAM_FRONT": 12_000, "CAM_BACK": 37_000}

# nuScenes' full lidarseg category list, in its raw-index order.
CATEGORY_NAMES = (
    "noise animal human.pedestrian.adult human.pedestrian.child human.pedestrian.construction_worker "
    "human.pedestrian.personal_mobility human.pedestrian.police_officer human.pedestrian.stroller "
    "human.pedestrian.wheelchair movable_object.barrier movable_object.debris movable_object.pushable_pullable "
    "movable_object.trafficcone static_object.bicycle_rack vehicle.bicycle vehicle.bus.bendy vehicle.bus.rigid "
    "vehicle.car vehicle.construction vehicle.emergency.ambulance vehicle.emergency.police vehicle.motorcycle "
    "vehicle.trailer vehicle.truck flat.driveable_surface flat.other flat.sidewalk flat.terrain static.manmade "
    "static.other static.vegetation vehicle.ego"
).split()

# Sensor mounts (ego_from_sensor), loosely like nuScenes: LIDAR_TOP yawed 90 deg, cameras x-right y-down z-fwd.
_CAM_FRONT_Q = Quaternion(0.5, -0.5, 0.5, -0.5)
MOUNTS = {
    "LIDAR_TOP": ([0.94, 0.0, 1.84], Quaternion(axis=[0, 0, 1], degrees=-90.3)),
    "CAM_FRONT": ([1.70, 0.01, 1.51], _CAM_FRONT_Q * Quaternion(axis=[1, 0, 0], degrees=0.4)),
    "CAM_BACK": ([0.03, 0.0, 1.57], Quaternion(axis=[0, 0, 1], degrees=180.0) * _CAM_FRONT_Q),
}


@dataclass(frozen=True)
class HandmadeWorld:
    dataroot: Path
    version: str
    known_pixel: tuple[float, float]  # where key0's first point lands in CAM_FRONT


def _ego_pose(t_us: int) -> tuple[list[float], Quaternion]:
    dt = (t_us - T0) * 1e-6
    return [1012.5 + 8.0 * dt, 1893.25 + 1.5 * dt, 0.2], Quaternion(axis=[0, 0, 1], degrees=33.0 + 6.0 * dt)


def _matrix(translation: list[float], q: Quaternion) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = q.rotation_matrix
    m[:3, 3] = translation
    return m


def _dump(root: Path, name: str, rows: list[dict]) -> None:
    (root / VERSION / f"{name}.json").write_text(json.dumps(rows, indent=1))


def build_handmade_world(root: Path) -> HandmadeWorld:
    """Write the dataroot under `root` and return its handle."""
    rng = np.random.default_rng(7)
    (root / VERSION).mkdir(parents=True)
    for sub in ("samples/LIDAR_TOP", "sweeps/LIDAR_TOP", "samples/CAM_FRONT", "samples/CAM_BACK",
                f"lidarseg/{VERSION}", "maps"):
        (root / sub).mkdir(parents=True)
    cv2.imwrite(str(root / "maps" / "map0.png"), np.zeros((8, 8), np.uint8))

    sensors, calibrated = [], []
    for channel, (translation, q) in MOUNTS.items():
        modality = "lidar" if channel.startswith("LIDAR") else "camera"
        sensors.append({"token": f"sensor_{channel}", "channel": channel, "modality": modality})
        calibrated.append({
            "token": f"cs_{channel}", "sensor_token": f"sensor_{channel}", "translation": translation,
            "rotation": list(q.elements),
            "camera_intrinsic": [[FX, 0.0, CX], [0.0, FX, CY], [0.0, 0.0, 1.0]] if modality == "camera" else [],
        })

    samples = [{"token": f"sample{i}", "timestamp": T0 + i * 500_000, "scene_token": "scene0",
                "prev": f"sample{i - 1}" if i else "", "next": "sample1" if i == 0 else ""} for i in range(2)]
    lidar_chain = [("sweep0", T0 - 250_000, False, "sample0"), ("key0", T0, True, "sample0"),
                   ("sweep1", T0 + 250_000, False, "sample1"), ("key1", T0 + 500_000, True, "sample1")]
    sample_data, ego_poses, lidarseg = [], [], []

    def add_sd(token: str, channel: str, t_us: int, key: bool, sample_token: str, filename: str,
               prev: str, nxt: str, size: tuple[int, int]) -> None:
        translation, q = _ego_pose(t_us)
        ego_poses.append({"token": f"ego_{token}", "timestamp": t_us, "translation": translation,
                          "rotation": list(q.elements)})
        sample_data.append({
            "token": token, "sample_token": sample_token, "ego_pose_token": f"ego_{token}",
            "calibrated_sensor_token": f"cs_{channel}", "timestamp": t_us, "fileformat": filename.rsplit(".", 1)[-1],
            "is_key_frame": key, "height": size[1], "width": size[0], "filename": filename, "prev": prev, "next": nxt,
        })

    for i, (token, t_us, key, sample_token) in enumerate(lidar_chain):
        folder = "samples" if key else "sweeps"
        filename = f"{folder}/LIDAR_TOP/{token}.pcd.bin"
        prev = lidar_chain[i - 1][0] if i else ""
        nxt = lidar_chain[i + 1][0] if i + 1 < len(lidar_chain) else ""
        add_sd(token, "LIDAR_TOP", t_us, key, sample_token, filename, prev, nxt, (0, 0))
        xyz = rng.uniform([-30, -30, -2], [30, 30, 3], size=(N_POINTS, 3))
        xyz[:5, :2] = rng.uniform(-0.8, 0.8, size=(5, 2))  # a few ego returns for the min_distance box
        points = np.column_stack([xyz, rng.uniform(0, 100, N_POINTS), rng.integers(0, 32, N_POINTS)])
        points.astype(np.float32).tofile(root / filename)
        if key:
            seg_name = f"lidarseg/{VERSION}/{token}_lidarseg.bin"
            rng.integers(0, 32, N_POINTS).astype(np.uint8).tofile(root / seg_name)
            lidarseg.append({"token": f"seg_{token}", "sample_data_token": token, "filename": seg_name})

    for channel, offset in CAM_OFFSET_US.items():
        for i in range(2):
            token = f"{channel.lower()}_{i}"
            filename = f"samples/{channel}/{token}.jpg"
            add_sd(token, channel, T0 + i * 500_000 + offset, True, f"sample{i}", filename,
                   f"{channel.lower()}_{i - 1}" if i else "", f"{channel.lower()}_1" if i == 0 else "", (W, H))
            image = rng.integers(0, 255, size=(H, W, 3), dtype=np.uint8)
            cv2.imwrite(str(root / filename), image)

    # The known-answer point, placed with the devkit's chain (pyquaternion), not ours.
    by_token = {r["token"]: r for r in sample_data}
    poses = {r["token"]: r for r in ego_poses}
    cal = {r["token"]: r for r in calibrated}

    def global_from(sd: dict) -> np.ndarray:
        pose, cs = poses[sd["ego_pose_token"]], cal[sd["calibrated_sensor_token"]]
        return (_matrix(pose["translation"], Quaternion(pose["rotation"]))
                @ _matrix(cs["translation"], Quaternion(cs["rotation"])))

    lidar_from_cam = np.linalg.inv(global_from(by_token["key0"])) @ global_from(by_token["cam_front_0"])
    p_lidar = lidar_from_cam @ np.array([0.0, 0.0, 10.0, 1.0])
    cloud = np.fromfile(root / "samples/LIDAR_TOP/key0.pcd.bin", dtype=np.float32).reshape(-1, 5)
    cloud[0, :3] = p_lidar[:3]
    cloud.tofile(root / "samples/LIDAR_TOP/key0.pcd.bin")

    _dump(root, "sensor", sensors)
    _dump(root, "calibrated_sensor", calibrated)
    _dump(root, "sample", samples)
    _dump(root, "sample_data", sample_data)
    _dump(root, "ego_pose", ego_poses)
    _dump(root, "lidarseg", lidarseg)
    _dump(root, "category", [{"token": f"cat{i}", "name": n, "description": "", "index": i}
                             for i, n in enumerate(CATEGORY_NAMES)])
    _dump(root, "scene", [{"token": "scene0", "log_token": "log0", "nbr_samples": 2, "name": "scene-0001",
                           "description": "hand-made", "first_sample_token": "sample0",
                           "last_sample_token": "sample1"}])
    _dump(root, "log", [{"token": "log0", "logfile": "", "vehicle": "v", "date_captured": "2018-08-01",
                         "location": "singapore-onenorth"}])
    _dump(root, "map", [{"token": "map0", "log_tokens": ["log0"], "category": "semantic_prior",
                         "filename": "maps/map0.png"}])
    for name in ("attribute", "visibility", "instance", "sample_annotation"):
        _dump(root, name, [])
    return HandmadeWorld(dataroot=root, version=VERSION, known_pixel=(CX, CY))


@pytest.fixture(scope="session")
def handmade_world(tmp_path_factory: pytest.TempPathFactory) -> HandmadeWorld:
    """The hand-made world, built once per session. Do not modify it; copy it with `world_copy`."""
    return build_handmade_world(tmp_path_factory.mktemp("handmade") / "nuscenes")


@pytest.fixture()
def world_copy(handmade_world: HandmadeWorld, tmp_path: Path) -> HandmadeWorld:
    """A private copy of the hand-made world that a test may corrupt."""
    root = tmp_path / "nuscenes"
    shutil.copytree(handmade_world.dataroot, root)
    return HandmadeWorld(dataroot=root, version=handmade_world.version, known_pixel=handmade_world.known_pixel)


def _edit_table(world: HandmadeWorld, name: str, token: str, **fields: object) -> None:
    path = world.dataroot / world.version / f"{name}.json"
    rows = json.loads(path.read_text())
    for row in rows:
        if row["token"] == token:
            row.update(fields)
    path.write_text(json.dumps(rows))


@pytest.fixture()
def edit_table() -> Callable[..., None]:
    """`edit_table(world, table, token, **fields)` overwrites fields of one record of a world copy."""
    return _edit_table
