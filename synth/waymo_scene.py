"""One synthetic Waymo frame, simulated: range images ray-cast pixel by pixel (TOP from each column's own
vehicle pose), labels, rolling-shutter camera images, and the rolling-shutter `lidar_camera_projection`.

The scene is the synthetic world's (`superflow.synth.world`); the vehicle is its ego, with a small
roll and pitch added so that every part of a pose matters. A range-image pixel's point is known
exactly: the hit of its ray, `origin + range * direction` in the world, which `FrameTruth` keeps in the
frame's vehicle frame (the pose at mid-frame), in row-major pixel order: what the official conversion
must give back from the stored float32 range and pose.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.geometry import invert_transform
from superflow.synth.categories import RAW_INDEX
from superflow.synth.raycast import GROUND, PrimitiveArrays, cast
from superflow.synth.render import render_camera
from superflow.synth.rig import CameraModel
from superflow.synth.shapes import CYLINDER
from superflow.synth.waymo_rig import FRAME_S, OPTICAL_FROM_CAMERA, Camera, Laser, rpy_from_rotation
from superflow.synth.world import SceneWorld

Pose = Callable[[float], np.ndarray]  # world <- vehicle at a scene time (seconds)
TOP_BAND_COLUMNS = 8  # TOP columns cast from one pose (the stored per-pixel pose is that pose)
CAMERA_BAND_ROWS = 16  # image rows rendered from one pose (rolling shutter: 5.6 ms of readout at 128 px)
CAMERA_RANGE_M = 120.0
SECOND_RETURN_GAP_M = 0.8  # foliage lets part of a pulse through: a second return this far behind

# Synthetic (nuScenes-lidarseg) raw class -> Waymo segmentation type (protos/segmentation.proto); the world's
# own choice for its shapes, not a claim about how the two taxonomies relate.
_WAYMO_TYPE = {
    "human.pedestrian.adult": 7, "human.pedestrian.child": 7, "human.pedestrian.construction_worker": 7,
    "human.pedestrian.personal_mobility": 7, "human.pedestrian.police_officer": 7, "human.pedestrian.stroller": 7,
    "human.pedestrian.wheelchair": 7, "movable_object.barrier": 20, "movable_object.trafficcone": 11,
    "vehicle.bicycle": 12, "vehicle.bus.bendy": 3, "vehicle.bus.rigid": 3, "vehicle.car": 1, "vehicle.construction": 4,
    "vehicle.emergency.ambulance": 4, "vehicle.emergency.police": 4, "vehicle.motorcycle": 13, "vehicle.trailer": 4,
    "vehicle.truck": 2, "flat.driveable_surface": 18, "flat.other": 20, "flat.sidewalk": 22, "flat.terrain": 21,
    "static.manmade": 14, "static.other": 10, "static.vegetation": 15,
}
WAYMO_TYPE_OF_RAW = np.zeros(32, dtype=np.int32)
for _name, _type in _WAYMO_TYPE.items():
    WAYMO_TYPE_OF_RAW[RAW_INDEX[_name]] = _type
_THINGS = np.array([1, 2, 3, 4, 5, 6, 7, 11, 12, 13])  # types that carry instance ids
_RIDERS = {12: 6, 13: 5}  # a ridden bicycle / motorcycle is a bicyclist / motorcyclist
_REFLECT = np.full(23, 0.25, dtype=np.float64)
_REFLECT[[18, 19, 11, 15, 1]] = (0.08, 0.8, 0.7, 0.12, 0.35)


@dataclass(frozen=True)
class LaserImages:
    """One LiDAR in one frame: per return, the (H, W, 4) range image, the (H, W, 2) label image and the
    true points of its valid pixels (N, 3) float64 (frame vehicle frame, row-major); TOP's (H, W, 6) pose."""

    images: dict[int, np.ndarray]
    labels: dict[int, np.ndarray]
    truth: dict[int, np.ndarray]
    pixel_pose: np.ndarray | None


def _labels(world: SceneWorld, prims: PrimitiveArrays, prim: np.ndarray, hit_world: np.ndarray) -> np.ndarray:
    """(..., 2) int32 (instance id, Waymo type) of ray hits."""
    safe = np.maximum(prim, 0)
    ground_class, paint = world.layout.lookup(hit_world[..., 0].reshape(-1), hit_world[..., 1].reshape(-1))
    ground_class, paint = ground_class.reshape(prim.shape), paint.reshape(prim.shape)
    raw = np.where(prim >= 0, prims.raw_class[safe], np.where(prim == GROUND, ground_class, 0))
    semantic = WAYMO_TYPE_OF_RAW[raw]
    semantic[(prim == GROUND) & paint & (semantic == 18)] = 19
    semantic[(prim >= 0) & (prims.kind[safe] == CYLINDER) & (semantic == 15)] = 16
    instance = np.where(prim >= 0, prims.instance[safe], 0).astype(np.int32)
    for object_id in np.unique(instance[instance > 0]).tolist():
        if world.objects[object_id - 1].attribute == "cycle.with_rider":
            rows = instance == object_id
            semantic[rows] = np.vectorize(lambda s: _RIDERS.get(int(s), int(s)))(semantic[rows])
    instance[~np.isin(semantic, _THINGS)] = 0
    return np.stack([instance, semantic], axis=-1).astype(np.int32)


def _rects(prims: PrimitiveArrays, origin: np.ndarray, dirs: np.ndarray, max_range: float) -> list[tuple[int, int, int, int, int]]:
    """Primitives whose bounding sphere can meet the band's rays (by distance and world azimuth)."""
    rows, cols = dirs.shape[:2]
    centre = prims.corners.mean(axis=1)
    radius = np.linalg.norm(prims.corners - centre[:, None, :], axis=2).max(axis=1)
    offset = centre - origin
    distance = np.linalg.norm(offset[:, :2], axis=1)
    azimuth = np.arctan2(dirs[..., 1], dirs[..., 0])
    mid = np.arctan2(np.sin(azimuth).mean(), np.cos(azimuth).mean())
    spread = float(np.max(np.abs((azimuth - mid + np.pi) % (2 * np.pi) - np.pi)))
    half = np.arcsin(np.clip(radius / np.maximum(distance, 1e-9), 0.0, 1.0))
    apart = np.abs((np.arctan2(offset[:, 1], offset[:, 0]) - mid + np.pi) % (2 * np.pi) - np.pi)
    near = (np.linalg.norm(offset, axis=1) - radius < max_range) & ((distance <= radius) | (apart <= half + spread + 0.02))
    return [(int(i), 0, rows, 0, cols) for i in np.flatnonzero(near)]


def _cast_grid(world: SceneWorld, prims: PrimitiveArrays, laser: Laser, rays: np.ndarray, world_from_lidar: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range (H, w) 0 = none, channels (H, w, 3) intensity/elongation/nlz, labels (H, w, 2)) of one pose."""
    origin = world_from_lidar[:3, 3]
    dirs = rays @ world_from_lidar[:3, :3].T
    hits = cast(origin, dirs, prims, _rects(prims, origin, dirs, laser.max_range_m), laser.max_range_m)
    valid = np.isfinite(hits.t) & (hits.t > 0.3)
    rng_t = np.where(valid, hits.t, 0.0)
    hit_world = origin + rng_t[..., None] * dirs
    labels = _labels(world, prims, np.where(valid, hits.prim, -2), hit_world)
    incidence = np.abs(np.einsum("khw,hwk->hw", hits.normal.astype(np.float64), dirs))
    intensity = _REFLECT[labels[..., 1]] * (0.3 + 0.7 * incidence) + rng.normal(0.0, 0.01, valid.shape)
    elongation = 0.05 + 0.3 * (1.0 - incidence)
    channels = np.stack([np.clip(intensity, 0.0, None), elongation, np.full(valid.shape, -1.0)], axis=-1)
    return rng_t, np.where(valid[..., None], channels, 0.0), np.where(valid[..., None], labels, 0)


def simulate_laser(world: SceneWorld, prims: PrimitiveArrays, laser: Laser, pose: Pose, t0: float,
                   rng: np.random.Generator) -> LaserImages:
    """One LiDAR's range images, labels and true points; TOP per column band, the others at mid-frame."""
    rays = laser.ray_grid()
    h, w = laser.height, laser.width
    ranges, channels, labels = np.zeros((h, w)), np.zeros((h, w, 3)), np.zeros((h, w, 2), np.int32)
    origins, dirs = np.zeros((h, w, 3)), np.zeros((h, w, 3))
    pixel_pose = np.zeros((h, w, 6)) if laser.laser == 1 else None
    times = laser.column_time_s(t0)
    step = TOP_BAND_COLUMNS if laser.laser == 1 else w
    for c0 in range(0, w, step):
        cols = slice(c0, min(w, c0 + step))
        t = float(times[cols].mean()) if laser.laser == 1 else t0 + FRAME_S / 2
        world_from_vehicle = pose(t)
        world_from_lidar = world_from_vehicle @ laser.vehicle_from_lidar
        ranges[:, cols], channels[:, cols], labels[:, cols] = _cast_grid(world, prims, laser, rays[:, cols],
                                                                         world_from_lidar, rng)
        origins[:, cols] = world_from_lidar[:3, 3]
        dirs[:, cols] = rays[:, cols] @ world_from_lidar[:3, :3].T
        if pixel_pose is not None:
            pixel_pose[:, cols] = [*rpy_from_rotation(world_from_vehicle[:3, :3]), *world_from_vehicle[:3, 3]]
    rows, columns = np.indices((h, w))
    channels[(ranges > 0) & (columns < max(1, w // 16)), 2] = 1.0  # a no-label zone behind the vehicle
    first = np.concatenate([ranges[..., None], channels], axis=-1)
    second_mask = (ranges > 0) & (labels[..., 1] == 15) & ((rows + columns) % 3 == 0) & (laser.laser == 1)
    second = np.zeros_like(first)
    second[second_mask, 0] = ranges[second_mask] + SECOND_RETURN_GAP_M
    second[second_mask, 1] = 0.5 * channels[second_mask, 0]
    second[second_mask, 2:] = channels[second_mask, 1:]
    vehicle_from_world = invert_transform(pose(t0 + FRAME_S / 2))
    truth = {}
    for ret, image, mask in ((1, first, ranges > 0), (2, second, second_mask)):
        points = origins[mask] + image[mask][:, :1] * dirs[mask]
        truth[ret] = points @ vehicle_from_world[:3, :3].T + vehicle_from_world[:3, 3]
    return LaserImages({1: first.astype(np.float32), 2: second.astype(np.float32)},
                       {1: labels, 2: np.where(second_mask[..., None], labels, 0).astype(np.int32)}, truth,
                       None if pixel_pose is None else pixel_pose.astype(np.float32))


def nearby(prims: PrimitiveArrays, centre: np.ndarray, radius_m: float) -> PrimitiveArrays:
    """The primitives whose bounding box comes within `radius_m` of `centre` (3,)."""
    low, high = prims.corners.min(axis=1), prims.corners.max(axis=1)
    gap = np.linalg.norm(np.maximum(np.maximum(low - centre, centre - high), 0.0), axis=1)
    keep = gap <= radius_m
    return PrimitiveArrays(**{f.name: getattr(prims, f.name)[keep] for f in dataclasses.fields(prims)})


def render_rolling(world: SceneWorld, prims: PrimitiveArrays, camera: Camera, pose: Pose, t0: float) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the image row band by band, each band from the vehicle pose at its readout time
    (primitives beyond `CAMERA_RANGE_M` are left out: at these image sizes they cover no pixel worth it)."""
    image = np.zeros((camera.height, camera.width, 3), dtype=np.uint8)
    prims = nearby(prims, pose(camera.pose_time_s(t0))[:3, 3], CAMERA_RANGE_M)
    rays_all = camera.pixel_rays(np.arange(camera.height))
    k = camera.intrinsics
    pinhole_u = k[0, 0] * rays_all[..., 0] + k[0, 2] - (np.arange(camera.width) + 0.5)[None, :]
    pinhole_v = k[1, 1] * rays_all[..., 1] + k[1, 2] - (np.arange(camera.height) + 0.5)[:, None]
    margin = int(np.ceil(max(np.abs(pinhole_u).max(), np.abs(pinhole_v).max()))) + 1
    camera_from_optical = invert_transform(OPTICAL_FROM_CAMERA)
    for r0 in range(0, camera.height, CAMERA_BAND_ROWS):
        r1 = min(camera.height, r0 + CAMERA_BAND_ROWS)
        t = float(camera.row_time_s(t0, (r0 + r1 - 1) / 2.0))
        global_from_optical = pose(t) @ camera.vehicle_from_camera @ camera_from_optical
        band_k = k.copy()
        band_k[1, 2] -= r0
        model = CameraModel(camera.name, camera.width, r1 - r0, band_k, np.eye(4), 0)
        image[r0:r1] = render_camera(model, rays_all[r0:r1], global_from_optical, prims, world.layout,
                                     margin_px=margin).rgb
    return image


def rolling_projection(camera: Camera, points_world: np.ndarray, pose: Pose, t0: float,
                       iterations: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, visible) of world points in the rolling-shutter camera: each point seen at the time its own
    image row is read (fixed point of row -> time -> pose -> row; rows' poses taken per image row)."""
    rows = np.arange(camera.height)
    optical_from_world = np.array([OPTICAL_FROM_CAMERA @ invert_transform(camera.vehicle_from_camera)
                                   @ invert_transform(pose(float(t))) for t in camera.row_time_s(t0, rows)])
    row = np.full(points_world.shape[0], camera.height // 2)
    for _ in range(iterations):
        transform = optical_from_world[row]
        optical = np.einsum("nij,nj->ni", transform[:, :3, :3], points_world) + transform[:, :3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = camera.pixel_of(optical)
        row = np.clip(np.nan_to_num(np.floor(v), nan=0.0), 0, camera.height - 1).astype(np.int64)
    visible = (optical[:, 2] > 0.5) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    visible &= np.hypot(optical[:, 0], optical[:, 1]) < 1.0 * optical[:, 2]  # inside the lens model's range
    return u, v, visible


def camera_projection(cameras: tuple[Camera, ...], points_world: np.ndarray, pose: Pose, t0: float) -> np.ndarray:
    """(N, 6) float32 [cam1, x1, y1, cam2, x2, y2]: the first two cameras (in CameraName order) that see
    each point, 0 where fewer do (`lidar_camera_projection`)."""
    out = np.zeros((points_world.shape[0], 6), dtype=np.float32)
    filled = np.zeros(points_world.shape[0], dtype=np.int64)
    for camera in cameras:
        u, v, visible = rolling_projection(camera, points_world, pose, t0)
        for slot in (0, 1):
            rows = visible & (filled == slot)
            out[rows, 3 * slot:3 * slot + 3] = np.stack([np.full(rows.sum(), camera.camera), u[rows], v[rows]], axis=1)
            filled[rows] += 1
            visible &= ~rows
    return out
