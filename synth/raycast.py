"""Vectorised ray casting against the ground plane and a set of primitives, with per-primitive culling.

Rays share one origin (a sensor centre) and are laid out on a 2D grid (camera rows x columns, LiDAR
rings x azimuths). Each primitive is tested only on the grid rectangle its bounding box can cover (see
`superflow.synth.culling`), then a z-buffer keeps the nearest hit. All inputs are in the world
(global) frame; ray parameters are in units of the direction vectors' length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.synth.shapes import BOX, CYLINDER, ELLIPSOID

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
    index, GROUND or MISS). Surface data is channel-first, (3, rows, cols) float32, because every
    consumer reads it per axis: `normal` world-frame unit normals, `local` and `local_normal` hit points
    and normals in the primitive's frame (the world frame for the ground); zeros where nothing was hit."""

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
    """Entry parameter (R,) of rays origin + t*dirs into one primitive, in its frame; inf where missed.
    `dirs` is (3, R), one row per axis: numpy reduces over a length-3 last axis slowly, rows are fast."""
    dx, dy, dz = dirs
    ox, oy, oz = (float(v) for v in origin)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == BOX:
            t_near = np.full(dx.shape, -np.inf)
            t_far = np.full(dx.shape, np.inf)
            for d, o, h in ((dx, ox, half[0]), (dy, oy, half[1]), (dz, oz, half[2])):
                inv = 1.0 / d
                t1, t2 = (-h - o) * inv, (h - o) * inv
                np.maximum(t_near, np.minimum(t1, t2), out=t_near)
                np.minimum(t_far, np.maximum(t1, t2), out=t_far)
            return np.where((t_near <= t_far) & (t_near > _EPS), t_near, np.inf)
        if kind == ELLIPSOID:
            ex, ey, ez = dx / half[0], dy / half[1], dz / half[2]
            px, py, pz = ox / half[0], oy / half[1], oz / half[2]
            a = ex * ex + ey * ey + ez * ez
            b = ex * px + ey * py + ez * pz
            disc = b * b - a * (px * px + py * py + pz * pz - 1.0)
            t = (-b - np.sqrt(disc)) / a
            return np.where((disc >= 0.0) & (t > _EPS), t, np.inf)
        if kind == CYLINDER:
            r, hz = half[0], half[2]
            a = dx * dx + dy * dy
            b = dx * ox + dy * oy
            disc = b * b - a * (ox * ox + oy * oy - r * r)
            t_side = (-b - np.sqrt(disc)) / a
            z_side = oz + t_side * dz
            t_side = np.where((disc >= 0.0) & (t_side > _EPS) & (np.abs(z_side) <= hz), t_side, np.inf)
            t_cap = ((hz if oz > 0.0 else -hz) - oz) / dz
            x, y = ox + t_cap * dx, oy + t_cap * dy
            t_cap = np.where((t_cap > _EPS) & (x * x + y * y <= r * r), t_cap, np.inf)
            return np.minimum(t_side, t_cap)
    raise ValueError(f"unknown primitive kind {kind}; expected BOX, CYLINDER or ELLIPSOID")


def _local_normals(kind: np.ndarray, points: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Outward unit normals (3, R) at hit points (3, R) on primitives of kinds (R,) with half extents
    (3, R), all in each primitive's own frame."""
    normal = np.zeros_like(points)
    rows = np.flatnonzero(kind == BOX)
    q = np.abs(points[:, rows] / half[:, rows])
    x_face = (q[0] >= q[1]) & (q[0] >= q[2])
    y_face = ~x_face & (q[1] >= q[2])
    for axis, face in ((0, x_face), (1, y_face), (2, ~x_face & ~y_face)):
        normal[axis, rows] = np.where(face, np.sign(points[axis, rows]), 0.0)
    rows = np.flatnonzero(kind == ELLIPSOID)
    normal[:, rows] = points[:, rows] / (half[:, rows] * half[:, rows])
    rows = np.flatnonzero(kind == CYLINDER)
    cap = np.abs(points[2, rows]) >= half[2, rows] * (1.0 - 1e-6)
    normal[0, rows] = np.where(cap, 0.0, points[0, rows])
    normal[1, rows] = np.where(cap, 0.0, points[1, rows])
    normal[2, rows] = np.where(cap, np.sign(points[2, rows]), 0.0)
    return normal / np.maximum(np.sqrt((normal * normal).sum(axis=0)), 1e-12)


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
        local_dirs = rotation.T @ dirs[r0:r1, c0:c1].reshape(-1, 3).T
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
    """World normals, local hit points and local normals (each (3, rows, cols) float32) of the winning
    surface of every ray."""
    flat_p, flat_t, flat_d = best_p.reshape(-1), best_t.reshape(-1), dirs.reshape(-1, 3)
    normal = np.zeros((3, flat_p.size), dtype=np.float32)
    local = np.zeros((3, flat_p.size), dtype=np.float32)
    local_normal = np.zeros((3, flat_p.size), dtype=np.float32)
    ground = np.flatnonzero(flat_p == GROUND)
    local[:, ground] = (origin + flat_t[ground, None] * flat_d[ground]).T
    normal[2, ground] = local_normal[2, ground] = 1.0
    hit = np.flatnonzero(flat_p >= 0)
    index = flat_p[hit]
    relative = (origin + flat_t[hit, None] * flat_d[hit] - prims.world_from_local[index, :3, 3]).T
    rotation = prims.world_from_local[:, :3, :3]
    if np.all(np.abs(rotation[:, 2, 2] - 1.0) < 1e-12):
        # Every primitive is only yawed (the generator builds no other kind): rotate x, y by the
        # per-ray cos/sin instead of gathering a 3x3 matrix per ray.
        c, s = rotation[index, 0, 0], rotation[index, 1, 0]
        points = np.stack([c * relative[0] + s * relative[1], c * relative[1] - s * relative[0], relative[2]])
        normals = _local_normals(prims.kind[index], points, prims.half_extent[index].T)
        world_normals = np.stack([c * normals[0] - s * normals[1], s * normals[0] + c * normals[1], normals[2]])
    else:
        per_ray = rotation[index]
        points = np.einsum("nji,jn->in", per_ray, relative)
        normals = _local_normals(prims.kind[index], points, prims.half_extent[index].T)
        world_normals = np.einsum("nij,jn->in", per_ray, normals)
    local[:, hit], local_normal[:, hit], normal[:, hit] = points, normals, world_normals
    shape = (3,) + best_t.shape
    return normal.reshape(shape), local.reshape(shape), local_normal.reshape(shape)
