"""Sensor simulation: camera images with per-pixel ground truth, and LiDAR sweeps with point labels.

Both sensors ray-cast the same primitives and ground raster (see `raycast`), so a LiDAR point and the
pixel it projects to agree on the class unless something occludes one sensor and not the other.
Appearance is class-dependent: base colour per class or instance, a procedural texture (noise,
windows, foliage, stripes, paving tiles, lane paint), Lambertian shading under a fixed sun and haze.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from superflow.synth import shapes
from superflow.synth.categories import RAW_INDEX
from superflow.synth.culling import camera_rects, lidar_rects
from superflow.synth.layout import GroundLayout
from superflow.synth.raycast import GROUND, MISS, PrimitiveArrays, RayHits, cast
from superflow.synth.rig import CameraModel, LidarModel
from superflow.pipeline.base.geometry import invert_transform

CAMERA_MAX_DEPTH_M = 200.0
_BAND_PIXELS = 1 << 18
_SUN = (np.array([0.45, 0.3, 0.84]) / np.linalg.norm([0.45, 0.3, 0.84])).astype(np.float32)
_SKY_HORIZON = np.array([0.78, 0.82, 0.9], dtype=np.float32)
_SKY_ZENITH = np.array([0.3, 0.45, 0.78], dtype=np.float32)
# Linear intensity quantised to 4096 levels -> sRGB-like uint8 (gamma 2.2), cheaper than a power per pixel.
_GAMMA = np.round(255.0 * np.power(np.arange(4096) / 4095.0, 1.0 / 2.2)).astype(np.uint8)
_NOISE = cv2.GaussianBlur(np.random.default_rng(20240521).random((256, 256)).astype(np.float32), (0, 0), 2.0)
_NOISE = (_NOISE - _NOISE.min()) / (_NOISE.max() - _NOISE.min())

_GROUND_ALBEDO = np.zeros((32, 3), dtype=np.float32)
_GROUND_ALBEDO[RAW_INDEX["flat.driveable_surface"]] = (0.2, 0.2, 0.22)
_GROUND_ALBEDO[RAW_INDEX["flat.sidewalk"]] = (0.55, 0.53, 0.5)
_GROUND_ALBEDO[RAW_INDEX["flat.terrain"]] = (0.3, 0.42, 0.16)
_GROUND_ALBEDO[RAW_INDEX["flat.other"]] = (0.58, 0.45, 0.33)
_PAINT = np.array([0.85, 0.85, 0.8], dtype=np.float32)

# LiDAR reflectivity per raw class (fraction of 255); retro-reflective paint and cones are bright.
_REFLECTIVITY = np.full(32, 0.25, dtype=np.float32)
for _name, _value in (("flat.driveable_surface", 0.08), ("flat.sidewalk", 0.2), ("flat.terrain", 0.15),
                      ("flat.other", 0.18), ("static.manmade", 0.3), ("static.vegetation", 0.12),
                      ("movable_object.trafficcone", 0.7), ("movable_object.barrier", 0.5), ("vehicle.car", 0.35)):
    _REFLECTIVITY[RAW_INDEX[_name]] = _value


@dataclass(frozen=True)
class CameraRender:
    """One rendered image (H, W, 3) uint8 RGB with ground truth: raw class (H, W) uint8 (0 = sky),
    object id (H, W) uint16 (0 = ground or sky) and camera depth z (H, W) float32 metres (0 = sky)."""

    rgb: np.ndarray
    raw_class: np.ndarray
    instance: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class LidarSweep:
    """Returns of one sweep in the LiDAR frame: points (N, 5) float32 (x, y, z, intensity 0..255, ring),
    raw class (N,) uint8 and object id (N,) uint16, ordered by azimuth column then ring."""

    points: np.ndarray
    raw_class: np.ndarray
    instance: np.ndarray


def _labels(hits: RayHits, prims: PrimitiveArrays, layout: GroundLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw class, object id and lane-paint flag per ray."""
    prim = hits.prim
    safe = np.maximum(prim, 0)
    ground_class, paint = layout.lookup(hits.local[0].astype(np.float64), hits.local[1].astype(np.float64))
    raw = np.where(prim >= 0, prims.raw_class[safe], np.where(prim == GROUND, ground_class, 0)).astype(np.uint8)
    instance = np.where(prim >= 0, prims.instance[safe], 0).astype(np.uint16)
    return raw, instance, paint & (prim == GROUND)


def _tile(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return _NOISE[np.floor(v).astype(np.int64) & 255, np.floor(u).astype(np.int64) & 255]


def _object_texture(kind: int, local: np.ndarray, local_normal: np.ndarray) -> np.ndarray:
    """Texture factor (R,) for rays that hit primitives of one texture kind, from local hit points and
    normals (3, R)."""
    up = np.abs(local_normal[2]) > 0.7
    # Planar coordinates on the face: (horizontal, z) on walls, (x, y) on roofs.
    horizontal = np.where(np.abs(local_normal[0]) > np.abs(local_normal[1]), local[1], local[0])
    u, v = np.where(up, local[0], horizontal), np.where(up, local[1], local[2])
    if kind == shapes.NOISE:
        return 0.85 + 0.3 * _tile(u * 4.0, v * 4.0)
    if kind == shapes.FOLIAGE:
        return 0.55 + 0.9 * _tile(u * 7.0, v * 7.0)
    if kind == shapes.WINDOWS:
        fu, fz = np.mod(horizontal / 3.2, 1.0), np.mod(local[2] / 3.3, 1.0)
        window = (fu > 0.25) & (fu < 0.75) & (fz > 0.3) & (fz < 0.8) & ~up
        return np.where(window, 0.3, 0.9 + 0.2 * _tile(u * 4.0, v * 4.0))
    if kind == shapes.STRIPES:
        return np.where(np.mod(horizontal / 0.6, 1.0) < 0.5, 1.0, 0.4)
    return np.ones(local.shape[1])


def _ground_texture(raw_class: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Texture factor (R,) of ground hits of one class at global x, y."""
    if raw_class == RAW_INDEX["flat.sidewalk"]:
        joint = (np.mod(x / 1.5, 1.0) < 0.06) | (np.mod(y / 1.5, 1.0) < 0.06)
        return np.where(joint, 0.7, 0.9 + 0.2 * _tile(x * 3.0, y * 3.0))
    if raw_class == RAW_INDEX["flat.terrain"]:
        return 0.6 + 0.8 * _tile(x * 1.5, y * 1.5)
    if raw_class == RAW_INDEX["flat.other"]:
        return 0.8 + 0.4 * _tile(x * 3.0, y * 3.0)
    return 0.85 + 0.3 * _tile(x * 3.0, y * 3.0)


def _shade(dirs: np.ndarray, ray_length: np.ndarray, hits: RayHits, prims: PrimitiveArrays, raw: np.ndarray,
           paint: np.ndarray) -> np.ndarray:
    """sRGB (rows, cols, 3) uint8. Rays are handled per texture kind and ground class so that each
    formula runs only on the rays it applies to."""
    shape = raw.shape
    prim, raw, paint = hits.prim.reshape(-1), raw.reshape(-1), paint.reshape(-1)
    local, local_normal = hits.local.reshape(3, -1), hits.local_normal.reshape(3, -1)
    colour = np.zeros((prim.size, 3), dtype=np.float32)
    obj = np.flatnonzero(prim >= 0)
    colour[obj] = prims.albedo[prim[obj]]
    factor = np.ones(prim.size, dtype=np.float32)
    texture = prims.texture[prim[obj]]
    for kind in np.unique(texture):
        rays = obj[texture == kind]
        factor[rays] = _object_texture(int(kind), local[:, rays], local_normal[:, rays])
    ground = np.flatnonzero(prim == GROUND)
    colour[ground] = np.where(paint[ground, None], _PAINT, _GROUND_ALBEDO[raw[ground]])
    ground_raw = raw[ground]
    for raw_class in np.unique(ground_raw):
        rays = ground[ground_raw == raw_class]
        factor[rays] = _ground_texture(int(raw_class), local[0, rays], local[1, rays])
    lambert = 0.35 + 0.65 * np.clip(_SUN @ hits.normal.reshape(3, -1), 0.0, 1.0)
    colour *= (factor * lambert)[:, None]
    length = ray_length.reshape(-1)
    elevation = np.clip(dirs[..., 2].reshape(-1) / length, 0.0, 1.0).astype(np.float32)
    sky = _SKY_HORIZON + (_SKY_ZENITH - _SKY_HORIZON) * np.sqrt(elevation)[:, None]
    miss = np.flatnonzero(prim == MISS)
    metres = (hits.t.reshape(-1) * length).astype(np.float32)
    metres[miss] = 0.0
    haze = (1.0 - np.exp(-metres / np.float32(400.0)))[:, None]
    colour = colour * (1.0 - haze) + sky * haze
    colour[miss] = sky[miss]
    levels = np.clip(colour * 4095.0 + 0.5, 0.0, 4095.0).astype(np.int16)
    return _GAMMA[levels].reshape(shape + (3,))


def render_camera(camera: CameraModel, rays_cam: np.ndarray, global_from_camera: np.ndarray, prims: PrimitiveArrays,
                  layout: GroundLayout, *, margin_px: int = 0) -> CameraRender:
    """Ray-cast one image through pixel centres. `rays_cam` is `rig.camera_ray_grid(camera)`, or any rays
    (z = 1) whose pixels lie within `margin_px` of where `camera.intrinsics` puts them (a lens)."""
    height, width = camera.height, camera.width
    cam_from_global = invert_transform(global_from_camera)
    rects = camera_rects(prims.corners, cam_from_global, camera.intrinsics, width, height, CAMERA_MAX_DEPTH_M,
                         margin_px)
    rgb = np.zeros((height, width, 3), dtype=np.uint8)
    raw_class = np.zeros((height, width), dtype=np.uint8)
    instance = np.zeros((height, width), dtype=np.uint16)
    depth = np.zeros((height, width), dtype=np.float32)
    origin = global_from_camera[:3, 3]
    band = max(1, _BAND_PIXELS // width)
    for row0 in range(0, height, band):
        row1 = min(height, row0 + band)
        dirs = rays_cam[row0:row1] @ global_from_camera[:3, :3].T
        band_rects = [(i, max(r0, row0) - row0, min(r1, row1) - row0, c0, c1) for i, r0, r1, c0, c1 in rects
                      if r0 < row1 and r1 > row0]
        # Rays have camera z = 1, so the ray parameter is the depth and the depth cap is exact.
        hits = cast(origin, dirs, prims, band_rects, CAMERA_MAX_DEPTH_M)
        raw, inst, paint = _labels(hits, prims, layout)
        ray_length = np.sqrt(np.einsum("ijk,ijk->ij", dirs, dirs))
        rgb[row0:row1] = _shade(dirs, ray_length, hits, prims, raw, paint)
        raw_class[row0:row1], instance[row0:row1] = raw, inst
        depth[row0:row1] = np.where(np.isfinite(hits.t), hits.t, 0.0)
    return CameraRender(rgb=rgb, raw_class=raw_class, instance=instance, depth=depth)


def simulate_sweep(lidar: LidarModel, rays_lidar: np.ndarray, global_from_lidar: np.ndarray, prims: PrimitiveArrays,
                   layout: GroundLayout, rng: np.random.Generator, range_noise_m: float) -> LidarSweep:
    """Ray-cast one sweep from the pose at its timestamp. `rays_lidar` is `rig.lidar_ray_grid(lidar)`
    (unit vectors, so the ray parameter is the range). Rays without a return within range are dropped."""
    rings, steps = rays_lidar.shape[:2]
    dirs = rays_lidar @ global_from_lidar[:3, :3].T
    rects = lidar_rects(prims.corners, invert_transform(global_from_lidar), rings, steps, lidar.max_range_m)
    hits = cast(global_from_lidar[:3, 3], dirs, prims, rects, lidar.max_range_m)
    raw, inst, paint = _labels(hits, prims, layout)
    # Firing order is azimuth column by column, the rings within a column: pick the returns in that
    # order once, as flat indices into the (ring, column) grid, then gather every array with them.
    valid = np.isfinite(hits.t) & (hits.t > 0.5)
    firing = np.flatnonzero(valid.T)
    ring_of, column_of = firing % rings, firing // rings
    flat = ring_of * steps + column_of
    ranges = hits.t.reshape(-1)[flat] + rng.normal(0.0, range_noise_m, flat.size)
    xyz = rays_lidar.reshape(-1, 3)[flat] * ranges[:, None]
    normal = hits.normal.reshape(3, -1)[:, flat].astype(np.float64)
    flat_dirs = dirs.reshape(-1, 3)[flat]
    incidence = np.abs(normal[0] * flat_dirs[:, 0] + normal[1] * flat_dirs[:, 1] + normal[2] * flat_dirs[:, 2])
    raw, inst = raw.reshape(-1)[flat], inst.reshape(-1)[flat]
    reflect = np.where(paint.reshape(-1)[flat], 0.8, _REFLECTIVITY[raw])
    intensity = np.clip(np.round(255.0 * reflect * (0.3 + 0.7 * incidence) + rng.normal(0.0, 2.0, flat.size)), 0, 255)
    points = np.concatenate([xyz, intensity[:, None], ring_of[:, None]], axis=1).astype(np.float32)
    return LidarSweep(points=points, raw_class=raw, instance=inst)
