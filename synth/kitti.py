"""A small SemanticKITTI-format dataset ray-cast from the synthetic world (camera-free).

`write_synthetic_kitti(out)` writes `out/dataset/sequences/NN/{velodyne, labels, calib.txt, poses.txt,
times.txt}` as the odometry archives lay it out (FORMATS.md section 1). Sequence NN is scene int(NN)
of the synthetic world (`superflow.synth.world`), driven at 10 Hz.

Frames and conventions:
- velodyne: x forward, y left, z up, 1.73 m above the ground (KITTI's mount); points are cast from one
  pose per scan, so they are ego-motion compensated as SemanticKITTI's are. Remission = the synthetic
  LiDAR intensity / 255, in [0, 1]. No ring is stored (the format has none).
- Tr = cam0_from_velo (cam0 x right, y down, z forward, a slightly rotated mount as a real calibration),
  and poses.txt line i = Tr @ velo(0)_from_velo(i) @ inv(Tr), the cam0 pose of scan i in scan 0's
  cam0, so the devkit's inv(Tr) @ P_i @ Tr gives the LiDAR poses back. Matrices are written `%.12e`
  (the real poses.txt has 6 digits; 12 keep the round trip at ~1e-11).
- labels: uint32 raw SemanticKITTI ids, the instance id (the synthetic object id; vehicles, people and
  riders only, as in SemanticKITTI) in the upper 16 bits; moving objects get the moving-* ids, ridden
  bicycles/motorcycles the rider classes, lane paint 60, tree trunks 71. Only sequences 00-10 get
  labels/, as in the real dataset.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.synth.categories import RAW_INDEX
from superflow.synth.raycast import PrimitiveArrays
from superflow.synth.render import simulate_sweep
from superflow.synth.rig import BEAM_ELEVATIONS_DEG, LidarModel, lidar_ray_grid
from superflow.synth.shapes import CYLINDER, SceneObject
from superflow.synth.snapshot import snapshotter
from superflow.pipeline.base.geometry import invert_transform, transform_from
from superflow.synth.transforms import rotation_x, rotation_y, rotation_z
from superflow.synth.world import SceneWorld, build_scene_world
from superflow.schemas.errors import ConfigError
from superflow.schemas.atomic import atomic_write_bytes

logger = logging.getLogger(__name__)

SCAN_PERIOD_S = 0.1
WORLD_BLOCK_S = 10.0
VELO_HEIGHT_M = 1.73
LIDAR_MAX_RANGE_M = 80.0
RANGE_NOISE_M = 0.01
# HDL-64E: 64 beams from +2.0 down to -24.9 deg (ring 0 is the lowest, as in the synthetic rig).
BEAMS_64_DEG: np.ndarray = np.linspace(-24.9, 2.0, 64)
LABELLED = frozenset(f"{i:02d}" for i in range(11))
_TRUNK_SLACK_M = 0.05  # range noise moves a trunk return off its cylinder by about 1 cm

# nuScenes-lidarseg raw index (synth categories) -> raw SemanticKITTI id of a static, riderless object.
_KITTI_OF_CATEGORY: dict[str, int] = {
    "noise": 0, "animal": 0, "vehicle.ego": 0,
    "human.pedestrian.adult": 30, "human.pedestrian.child": 30, "human.pedestrian.construction_worker": 30,
    "human.pedestrian.personal_mobility": 30, "human.pedestrian.police_officer": 30,
    "human.pedestrian.stroller": 30, "human.pedestrian.wheelchair": 30,
    "movable_object.barrier": 51, "movable_object.debris": 99, "movable_object.pushable_pullable": 99,
    "movable_object.trafficcone": 99, "static_object.bicycle_rack": 99,
    "vehicle.bicycle": 11, "vehicle.bus.bendy": 13, "vehicle.bus.rigid": 13, "vehicle.car": 10,
    "vehicle.construction": 20, "vehicle.emergency.ambulance": 20, "vehicle.emergency.police": 20,
    "vehicle.motorcycle": 15, "vehicle.trailer": 20, "vehicle.truck": 18,
    "flat.driveable_surface": 40, "flat.other": 49, "flat.sidewalk": 48, "flat.terrain": 72,
    "static.manmade": 50, "static.other": 52, "static.vegetation": 70,
}
KITTI_OF_RAW: np.ndarray = np.array([_KITTI_OF_CATEGORY[name] for name in sorted(RAW_INDEX, key=RAW_INDEX.get)],
                                    dtype=np.uint32)
# SemanticKITTI gives instance ids to these classes only (vehicles, people, riders and their moving-*).
KITTI_THING_IDS = np.array([10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 252, 253, 254, 255, 256, 257, 258, 259],
                           dtype=np.uint32)
_RIDDEN = {11: 31, 15: 32}  # bicycle -> bicyclist, motorcycle -> motorcyclist
_MOVING = {10: 252, 31: 253, 30: 254, 32: 255, 13: 257, 18: 258, 20: 259}

# Rows of KITTI sequence 00's P0..P3 (cam0..cam3 projections, 1241x376 images).
_PROJECTIONS = {
    "P0": [[718.856, 0.0, 607.1928, 0.0], [0.0, 718.856, 185.2157, 0.0], [0.0, 0.0, 1.0, 0.0]],
    "P1": [[718.856, 0.0, 607.1928, -386.1448], [0.0, 718.856, 185.2157, 0.0], [0.0, 0.0, 1.0, 0.0]],
    "P2": [[718.856, 0.0, 607.1928, 45.38225], [0.0, 718.856, 185.2157, -0.1130887], [0.0, 0.0, 1.0, 3.779761e-03]],
    "P3": [[718.856, 0.0, 607.1928, -337.2877], [0.0, 718.856, 185.2157, 2.369057], [0.0, 0.0, 1.0, 4.915215e-03]],
}
# cam0 axes (x right, y down, z forward) in the velodyne frame (x forward, y left, z up).
_CAM_FROM_VELO_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class SyntheticKitti:
    """What `write_synthetic_kitti` wrote: `root` (the `dataset/` folder holding `sequences/`), the
    sequences, the true LiDAR poses velo(0)_from_velo(i) per sequence ((S, 4, 4) float64), the true
    Tr = cam0_from_velo (4, 4) float64, and the wall time."""

    root: Path
    sequences: tuple[str, ...]
    lidar_poses: dict[str, np.ndarray]
    cam0_from_velo: np.ndarray
    seconds: float


def cam0_from_velo() -> np.ndarray:
    """The synthetic Tr: (4, 4) float64, an exact rotation (a few tenths of a degree off the axes)."""
    mount = rotation_x(np.deg2rad(0.45)) @ rotation_y(np.deg2rad(-0.3)) @ rotation_z(np.deg2rad(0.25))
    return transform_from(mount @ _CAM_FROM_VELO_AXES, [-0.0119846, -0.0540398, -0.2921969])


def velodyne_model(*, beams: int, azimuth_steps: int) -> LidarModel:
    """The synthetic velodyne: ego_from_lidar is a pure lift (the LiDAR frame is the ego frame, raised)."""
    if beams == 64:
        elevations = BEAMS_64_DEG
    elif beams == 32:
        elevations = BEAM_ELEVATIONS_DEG
    else:
        raise ConfigError(f"synthetic KITTI: beams must be 64 (HDL-64E) or 32 (HDL-32E), got {beams}")
    if not 32 <= azimuth_steps <= 8192:
        raise ConfigError(f"synthetic KITTI: azimuth_steps must be within 32..8192, got {azimuth_steps}")
    return LidarModel(ego_from_lidar=transform_from(np.eye(3), [0.0, 0.0, VELO_HEIGHT_M]),
                      elevations_rad=np.deg2rad(elevations), azimuth_steps=azimuth_steps,
                      max_range_m=LIDAR_MAX_RANGE_M)


def kitti_labels(raw_class: np.ndarray, instance: np.ndarray, xyz_global: np.ndarray, world: SceneWorld,
                 prims: PrimitiveArrays) -> np.ndarray:
    """Raw SemanticKITTI labels (N,) uint32 of one scan's points.

    Args:
        raw_class: (N,) uint8 synthetic (nuScenes-lidarseg) raw class per point.
        instance: (N,) uint16 synthetic object id per point (0 = ground).
        xyz_global: (N, 3) float64 points in the world frame.
        world: the scene, for the objects' motion and the lane-paint raster.
        prims: the primitives at the scan's time, for the tree trunks.
    """
    semantic = KITTI_OF_RAW[raw_class]
    ground = (instance == 0) & (raw_class == RAW_INDEX["flat.driveable_surface"])
    _, paint = world.layout.lookup(xyz_global[:, 0], xyz_global[:, 1])
    semantic[ground & paint] = 60
    trunk = np.zeros(len(semantic), dtype=bool)
    for object_id in np.unique(instance[instance > 0]).tolist():
        obj: SceneObject = world.objects[object_id - 1]
        rows = instance == object_id
        base = int(KITTI_OF_RAW[obj.raw_class])
        if obj.attribute == "cycle.with_rider":
            base = _RIDDEN.get(base, base)
        if obj.motion is not None:
            base = _MOVING.get(base, base)
        semantic[rows] = base
        if obj.raw_class == RAW_INDEX["static.vegetation"]:
            trunk |= rows & _on_trunk(xyz_global, prims, object_id)
    semantic[trunk] = 71
    things = np.isin(semantic, KITTI_THING_IDS)
    return semantic | (np.where(things, instance, 0).astype(np.uint32) << 16)


def _on_trunk(xyz_global: np.ndarray, prims: PrimitiveArrays, object_id: int) -> np.ndarray:
    """(N,) bool: points on a vegetation cylinder (a trunk) of object `object_id`."""
    hit = np.zeros(len(xyz_global), dtype=bool)
    for index in np.flatnonzero((prims.instance == object_id) & (prims.kind == CYLINDER)).tolist():
        local_from_world = invert_transform(prims.world_from_local[index])
        local = xyz_global @ local_from_world[:3, :3].T + local_from_world[:3, 3]
        radius, half_height = prims.half_extent[index, 0], prims.half_extent[index, 2]
        hit |= (np.hypot(local[:, 0], local[:, 1]) <= radius + _TRUNK_SLACK_M) & (
            np.abs(local[:, 2]) <= half_height + _TRUNK_SLACK_M)
    return hit


def _matrix_line(matrix: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(matrix, dtype=np.float64)[:3, :4].reshape(-1))


def _write_sequence(folder: Path, sequence: str, *, scans: int, seed: int, lidar: LidarModel,
                    rays: np.ndarray, tr: np.ndarray) -> np.ndarray:
    """Simulate and write one sequence; returns its true LiDAR poses (S, 4, 4) float64."""
    # The world's extent (and so its random draws) depends on the duration; rounding it up to whole
    # blocks keeps scan i identical whatever the scan count, within a block.
    duration = WORLD_BLOCK_S * math.ceil((scans * SCAN_PERIOD_S + 1.0) / WORLD_BLOCK_S)
    world = build_scene_world(seed, int(sequence), duration)
    snap = snapshotter(world)
    times = SCAN_PERIOD_S * np.arange(scans)
    global_from_velo = np.array([world.ego.global_from_object(world.curve, float(t)) @ lidar.ego_from_lidar
                                 for t in times])
    velo0_from_velo = invert_transform(global_from_velo[0])[None] @ global_from_velo
    for i, t in enumerate(times):
        rng = np.random.default_rng([seed, int(sequence), i, 17])
        prims = snap.at(float(t))
        sweep = simulate_sweep(lidar, rays, global_from_velo[i], prims, world.layout, rng, RANGE_NOISE_M)
        xyz = sweep.points[:, :3].astype(np.float64)
        remission = np.clip(sweep.points[:, 3] / 255.0, 0.0, 1.0) + 0.0  # + 0.0 turns -0.0 into 0.0
        scan = np.column_stack([sweep.points[:, :3], remission]).astype("<f4")
        atomic_write_bytes(folder / "velodyne" / f"{i:06d}.bin", scan.tobytes())
        if sequence in LABELLED:
            xyz_global = xyz @ global_from_velo[i, :3, :3].T + global_from_velo[i, :3, 3]
            labels = kitti_labels(sweep.raw_class, sweep.instance, xyz_global, world, prims)
            atomic_write_bytes(folder / "labels" / f"{i:06d}.label", labels.astype("<u4").tobytes())
    velo_from_cam0 = invert_transform(tr)
    poses = "".join(_matrix_line(tr @ pose @ velo_from_cam0) + "\n" for pose in velo0_from_velo)
    atomic_write_bytes(folder / "poses.txt", poses.encode())
    calib = [f"{key}: {_matrix_line(np.vstack([rows, [0.0, 0.0, 0.0, 1.0]]))}\n" for key, rows in _PROJECTIONS.items()]
    atomic_write_bytes(folder / "calib.txt", ("".join(calib) + f"Tr: {_matrix_line(tr)}\n").encode())
    atomic_write_bytes(folder / "times.txt", "".join(f"{t:.6e}\n" for t in times).encode())
    _remove_stale(folder, scans)
    return velo0_from_velo


def _remove_stale(folder: Path, scans: int) -> None:
    """Scans of an earlier, longer run would have no pose in the new poses.txt: remove them."""
    for sub, suffix in (("velodyne", ".bin"), ("labels", ".label")):
        for path in sorted((folder / sub).glob(f"*{suffix}")):
            if not path.stem.isdigit() or int(path.stem) >= scans or (sub == "labels" and folder.name not in LABELLED):
                logger.info("removing %s, left by an earlier run", path)
                path.unlink()


def write_synthetic_kitti(
    out: Path | str,
    *,
    sequences: Sequence[str] = ("00", "08"),
    scans_per_sequence: int = 3,
    seed: int = 0,
    azimuth_steps: int = 360,
    beams: int = 64,
) -> SyntheticKitti:
    """Write a SemanticKITTI-format dataset under `out/dataset/sequences/`; same arguments -> same bytes.

    Args:
        out: the folder to write `dataset/` into (existing files of the same names are replaced).
        sequences: two-digit sequence names; 00-10 get labels, 11-21 (the test split) do not.
        scans_per_sequence: scans per sequence, 0.1 s apart.
        seed: the synthetic world's seed; sequence NN is its scene int(NN).
        azimuth_steps: firings per revolution (360 -> 1 degree; KITTI's HDL-64E fires ~2000).
        beams: 64 (HDL-64E, as KITTI) or 32 (HDL-32E).

    Raises:
        ConfigError: a sequence name is not two digits, or a count is out of range.
    """
    start = time.perf_counter()
    names = tuple(str(s) for s in sequences)
    bad = [s for s in names if len(s) != 2 or not s.isdigit()]
    if bad or not names or len(set(names)) != len(names):
        raise ConfigError(
            f"synthetic KITTI: sequences must be distinct two-digit names such as '08', got {list(names)}"
        )
    if scans_per_sequence < 1:
        raise ConfigError(f"synthetic KITTI: scans_per_sequence must be >= 1, got {scans_per_sequence}")
    if not 0 <= seed < 2**31:
        raise ConfigError(f"synthetic KITTI: seed must be in [0, 2**31), got {seed}")
    lidar = velodyne_model(beams=beams, azimuth_steps=azimuth_steps)
    rays = lidar_ray_grid(lidar)
    root = Path(out) / "dataset"
    tr = cam0_from_velo()
    poses = {}
    for sequence in names:
        folder = root / "sequences" / sequence
        poses[sequence] = _write_sequence(folder, sequence, scans=scans_per_sequence, seed=seed, lidar=lidar,
                                          rays=rays, tr=tr)
    seconds = time.perf_counter() - start
    logger.info("synthetic SemanticKITTI %s: sequences %s, %d scans each, in %.1f s", root, list(names),
                scans_per_sequence, seconds)
    return SyntheticKitti(root=root, sequences=names, lidar_poses=poses, cam0_from_velo=tr, seconds=seconds)
