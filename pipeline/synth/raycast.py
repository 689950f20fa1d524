"""Vectorised ray casting against the ground plane and a set of primitives, with per-primitive culling.

Rays share one origin (a sensor centre) and are laid out on a 2D grid (camera rows x columns, LiDAR
rings x azimuths). Each primitive is tested only on the grid rectangle its bounding box can cover (see
`superflow.pipeline.synth.culling`), then a z-buffer keeps the nearest hit. All inputs are in the world
(global) frame; ray parameters are in units of the direction vectors' length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.synth.shapes import BOX, CYLINDER, ELLIPSOID

GROUND, MISS = -1, -2
_EPS = 1e-6


@dataclass(frozen=True)
class PrimitiveArrays:
    """All primitives of a scene at one instant. P primitives: `kind` (P,) int8, `world_from_local`
    (P, 4, 4) float64, `half_extent` (P, 3) float64, `raw_class` (P,) uint8, `instance` (P,) uint16
    (object id), `albedo` (P, 3) float32, `texture` (P,) int8, `corners` (P, 8, 3) float64 world-frame
    corners of each primitive's bounding box (corner i has signs from bits x=1, y=2, z=4)."""

    kind: np.ndarray
    world_from_local: np.ndarray
    half_extent: np.ndarray
    raw_class: np.ndarray
    instance: np.ndarray
    albedo: np.ndarray
    texture: np.ndarray
    corners: np.ndarray


@dataclass(frozen=True)
class RayHits:
    """Nearest hits on a (rows, cols) ray grid: `t` float64 (inf = no hit), `prim` int32 (primitive
    index, GROUND or MISS), `normal` (rows, cols, 3) float32 world-frame unit normals, `local` and
    `local_normal` (rows, cols, 3) float32 hit points and normals in the primitive's frame (the world
    frame for the ground)."""

    t: np.ndarray
    prim: np.ndarray
    normal: np.ndarray
    local: np.ndarray
    local_normal: np.ndarray


_SIGNS = np.array([[(i & 1) * 2 - 1, ((i >> 1) & 1) * 2 - 1, ((i >> 2) & 1) * 2 - 1] for i in range(8)], dtype=np.float64)


def box_corners(world_from_local: np.ndarray, half_extent: np.ndarray) -> np.ndarray:
    """World corners (P, 8, 3) of boxes given (P, 4, 4) poses and (P, 3) half sizes."""
    local = _SIGNS[None, :, :] * half_extent[:, None, :]
    return np.einsum("pij,pkj->pki", world_from_local[:, :3, :3], local) + world_from_local[:, None, :3, 3]


def _intersect(kind: int, origin: np.ndarray, dirs: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Entry parameter (R,) of rays origin + t*dirs (local frame, dirs (R, 3)) into one primitive; inf if missed."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == BOX:
            inv = 1.0 / dirs
            t1 = (-half - origin) * inv
            t2 = (half - origin) * inv
            t_near = np.minimum(t1, t2).max(axis=1)
            t_far = np.maximum(t1, t2).min(axis=1)
            hit = (t_near <= t_far) & (t_near > _EPS)
            return np.where(hit, t_near, np.inf)
        if kind == ELLIPSOID:
            o, d = origin / half, dirs / half
            a = np.einsum("ij,ij->i", d, d)
            b = d @ o
            c = float(o @ o) - 1.0
            disc = b * b - a * c
            t = (-b - np.sqrt(disc)) / a
            return np.where((disc >= 0.0) & (t > _EPS), t, np.inf)
        if kind == CYLINDER:
            r, hz = half[0], half[2]
            a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
            b = dirs[:, 0] * origin[0] + dirs[:, 1] * origin[1]
            c = origin[0] ** 2 + origin[1] ** 2 - r * r
            disc = b * b - a * c
            t_side = (-b - np.sqrt(disc)) / a
            z_side = origin[2] + t_side * dirs[:, 2]
            t_side = np.where((disc >= 0.0) & (t_side > _EPS) & (np.abs(z_side) <= hz), t_side, np.inf)
            cap = hz if origin[2] > 0.0 else -hz
            t_cap = (cap - origin[2]) / dirs[:, 2]
            x, y = origin[0] + t_cap * dirs[:, 0], origin[1] + t_cap * dirs[:, 1]
            t_cap = np.where((t_cap > _EPS) & (x * x + y * y <= r * r), t_cap, np.inf)
            return np.minimum(t_side, t_cap)
    raise ValueError(f"unknown primitive kind {kind}; expected BOX, CYLINDER or ELLIPSOID")


def _local_normals(kind: int, points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Outward unit normals (R, 3) at hit points (R, 3) on one primitive, in its frame."""
    if kind == BOX:
        axis = np.abs(points / half).argmax(axis=1)
        normal = np.zeros_like(points)
        rows = np.arange(len(points))
        normal[rows, axis] = np.sign(points[rows, axis])
        return normal
    if kind == ELLIPSOID:
        normal = points / (half * half)
    else:
        cap = np.abs(points[:, 2]) >= half[2] * (1.0 - 1e-6)
        normal = np.where(cap[:, None], np.array([0.0, 0.0, 1.0]) * np.sign(points[:, 2:3]),
                          points * np.array([1.0, 1.0, 0.0]))
    return normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)


def cast(origin: np.ndarray, dirs: np.ndarray, prims: PrimitiveArrays, rects: list[tuple[int, int, int, int, int]],
         max_t: float) -> RayHits:
    """Cast a (rows, cols, 3) grid of world-frame rays from `origin` (3,) against the ground z = 0 and
    the primitives listed in `rects` as (index, row0, row1, col0, col1), half-open grid rectangles."""
    rows, cols = dirs.shape[:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = -origin[2] / dirs[..., 2]
    best_t = np.where((dirs[..., 2] < 0.0) & (t_ground <= max_t), t_ground, np.inf)
    best_p = np.where(np.isfinite(best_t), GROUND, MISS).astype(np.int32)
    for index, r0, r1, c0, c1 in rects:
        rotation = prims.world_from_local[index, :3, :3]
        local_dirs = dirs[r0:r1, c0:c1].reshape(-1, 3) @ rotation
        local_origin = rotation.T @ (origin - prims.world_from_local[index, :3, 3])
        t = _intersect(int(prims.kind[index]), local_origin, local_dirs, prims.half_extent[index]).reshape(r1 - r0, c1 - c0)
        view_t, view_p = best_t[r0:r1, c0:c1], best_p[r0:r1, c0:c1]
        closer = t < view_t
        view_t[closer] = t[closer]
        view_p[closer] = index
    best_t = np.where(best_t <= max_t, best_t, np.inf)
    best_p = np.where(np.isfinite(best_t), best_p, MISS).astype(np.int32)
    normal, local, local_normal = _surface(origin, dirs, prims, best_t, best_p)
    return RayHits(t=best_t, prim=best_p, normal=normal, local=local, local_normal=local_normal)


def _surface(origin: np.ndarray, dirs: np.ndarray, prims: PrimitiveArrays, best_t: np.ndarray,
             best_p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World normals, local hit points and local normals for the winning primitive of every ray."""
    flat_p, flat_t, flat_d = best_p.reshape(-1), best_t.reshape(-1), dirs.reshape(-1, 3)
    normal = np.zeros((flat_p.size, 3), dtype=np.float32)
    local = np.zeros((flat_p.size, 3), dtype=np.float32)
    local_normal = np.zeros((flat_p.size, 3), dtype=np.float32)
    ground = np.flatnonzero(flat_p == GROUND)
    normal[ground, 2] = 1.0
    local_normal[ground, 2] = 1.0
    local[ground] = origin + flat_t[ground, None] * flat_d[ground]
    hit = np.flatnonzero(flat_p >= 0)
    order = hit[np.argsort(flat_p[hit], kind="stable")]
    winners, starts = np.unique(flat_p[order], return_index=True)
    for index, rays in zip(winners, np.split(order, starts[1:])):
        pose = prims.world_from_local[index]
        rotation = pose[:3, :3]
        points = (origin - pose[:3, 3]) @ rotation + flat_t[rays, None] * (flat_d[rays] @ rotation)
        local[rays] = points
        local_normal[rays] = _local_normals(int(prims.kind[index]), points, prims.half_extent[index])
        normal[rays] = local_normal[rays] @ rotation.T
    shape = best_t.shape + (3,)
    return normal.reshape(shape), local.reshape(shape), local_normal.reshape(shape)
