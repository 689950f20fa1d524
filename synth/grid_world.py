"""A tiny static world scanned by an organised spinning LiDAR: the geometry the camera-free synthetic
writers share (`synth/rellis3d.py`, `synlidar.py`, `daps3d.py`, `synth4d.py`), each of which names the
world's parts in its own dataset's raw label ids and writes them in its own file format.

World frame: x forward along the drive, y left, z up, the ground the plane z = 0. A *road* band
|y| < ROAD_HALF_WIDTH_M runs along x; the rest of the ground is *verge*. Standing on it: tree trunks and
poles (vertical cylinders) and vehicles and people (axis-aligned boxes), placed once per scene from the
seed, so consecutive scans of a scene see the same world (temporal voting can find neighbours).

The LiDAR rides at height `sensor_height_m` above (ego_x, 0), its axes the world's (LiDAR frame = world
frame shifted), and fires `beams` elevations at `columns` azimuths; firing (column c, beam b) is grid
cell c * beams + b, as an organised Ouster scan stores it. A ray that hits nothing within `max_range_m`
is a no-return cell (`part == NONE`, xyz 0).

`scene_scans` is the loop the writers share: one world per scene, then each scan of it from its own
generator, which the writer goes on drawing from for its intensities and label ids (same seed, same bytes).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

# What a ray hit (the writers map these to raw label ids).
NONE, ROAD, VERGE, TRUNK, POLE, VEHICLE, PERSON = range(7)
PART_NAMES = ("none", "road", "verge", "trunk", "pole", "vehicle", "person")
ROAD_HALF_WIDTH_M = 3.5


@dataclass(frozen=True)
class World:
    """Cylinders (K, 4) [x, y, radius, height] with their parts (K,), boxes (J, 6) [x0, y0, z0, x1, y1, z1]
    with their parts (J,)."""

    cylinders: np.ndarray
    cylinder_parts: np.ndarray
    boxes: np.ndarray
    box_parts: np.ndarray


@dataclass(frozen=True)
class GridScan:
    """One organised scan: xyz (B*C, 3) float32 in the LiDAR frame (0 where no return), part (B*C,)
    int64, range (B*C,) float64 metres (0 where no return); cell i = column (i // B), beam (i % B)."""

    xyz: np.ndarray
    part: np.ndarray
    range_m: np.ndarray

    def returns(self) -> GridScan:
        """The cells with a return only, in grid order (no longer organised: cell i is not column i // B)."""
        hit = self.part != NONE
        return GridScan(xyz=self.xyz[hit], part=self.part[hit], range_m=self.range_m[hit])


@dataclass(frozen=True)
class Lidar:
    """A writer's spinning LiDAR: its beams' elevations (B,) degrees in grid order, its height above the
    ground and its range."""

    elevations_deg: np.ndarray
    height_m: float
    max_range_m: float


@dataclass(frozen=True)
class SceneScan:
    """One scan of a scene: its number, the ego x it was taken at, its organised grid, and its generator
    (already drawn from for the range noise), for the writer's own draws."""

    number: int
    ego_x: float
    grid: GridScan
    rng: np.random.Generator


def build_world(rng: np.random.Generator, *, length_m: float = 60.0) -> World:
    """A roadside scene along x in [-length_m / 3, length_m]: trees and poles on the verges, vehicles on
    the road, people on the verges."""
    def spots(count: int, side_min: float, side_max: float) -> tuple[np.ndarray, np.ndarray]:
        x = rng.uniform(-length_m / 3, length_m, count)
        y = rng.uniform(side_min, side_max, count) * rng.choice([-1.0, 1.0], count)
        return x, y

    tx, ty = spots(14, 5.0, 14.0)
    px, py = spots(6, 4.0, 5.0)
    cylinders = np.vstack([np.column_stack([tx, ty, rng.uniform(0.25, 0.5, 14), rng.uniform(4.0, 9.0, 14)]),
                           np.column_stack([px, py, np.full(6, 0.12), rng.uniform(3.0, 6.0, 6)])])
    cylinder_parts = np.array([TRUNK] * 14 + [POLE] * 6)
    vx, _ = spots(5, 0.0, 0.0)
    vy = rng.choice([-1.75, 1.75], 5)
    cars = np.column_stack([vx - 2.2, vy - 0.9, np.zeros(5), vx + 2.2, vy + 0.9, rng.uniform(1.4, 2.2, 5)])
    hx, hy = spots(5, 4.0, 6.0)
    people = np.column_stack([hx - 0.25, hy - 0.25, np.zeros(5), hx + 0.25, hy + 0.25, rng.uniform(1.5, 1.9, 5)])
    return World(cylinders, cylinder_parts, np.vstack([cars, people]), np.array([VEHICLE] * 5 + [PERSON] * 5))


def ray_directions(elevations_deg: np.ndarray, columns: int) -> np.ndarray:
    """(C * B, 3) unit directions, column-major (cell c * B + b); azimuth of column c = 2 pi c / C."""
    azimuth = 2.0 * np.pi * np.arange(columns) / columns
    elevation = np.deg2rad(np.asarray(elevations_deg, dtype=np.float64))
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")  # (C, B)
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)


def _cylinder_hits(origin: np.ndarray, dirs: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """(M,) nearest cylinder distance (inf: none) and its part."""
    best = np.full(len(dirs), np.inf)
    part = np.zeros(len(dirs), np.int64)
    for (cx, cy, radius, height), kind in zip(world.cylinders, world.cylinder_parts):
        ox, oy = origin[0] - cx, origin[1] - cy
        a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
        b = 2.0 * (ox * dirs[:, 0] + oy * dirs[:, 1])
        disc = b * b - 4.0 * a * (ox * ox + oy * oy - radius * radius)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2.0 * a)
        z = origin[2] + t * dirs[:, 2]
        ok = (disc > 0) & (t > 0) & (z >= 0) & (z <= height) & (t < best)
        best[ok], part[ok] = t[ok], kind
    return best, part


def _box_hits(origin: np.ndarray, dirs: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """(M,) nearest box distance (inf: none) and its part (slab method)."""
    best = np.full(len(dirs), np.inf)
    part = np.zeros(len(dirs), np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / dirs
        for box, kind in zip(world.boxes, world.box_parts):
            t0 = (box[:3] - origin) * inverse
            t1 = (box[3:] - origin) * inverse
            near = np.nanmax(np.minimum(t0, t1), axis=1)
            far = np.nanmin(np.maximum(t0, t1), axis=1)
            ok = (near <= far) & (near > 0) & (near < best)
            best[ok], part[ok] = near[ok], kind
    return best, part


def scan_world(world: World, *, ego_x: float, sensor_height_m: float, elevations_deg: np.ndarray, columns: int,
               max_range_m: float, rng: np.random.Generator, range_noise_m: float = 0.01) -> GridScan:
    """Scan `world` from (ego_x, 0, sensor_height_m): the organised grid of every firing."""
    dirs = ray_directions(elevations_deg, columns)
    origin = np.array([ego_x, 0.0, sensor_height_m])
    with np.errstate(divide="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, -sensor_height_m / dirs[:, 2], np.inf)
    with np.errstate(invalid="ignore"):
        ground_y = t_ground * dirs[:, 1]
    ground_part = np.where(np.abs(ground_y) < ROAD_HALF_WIDTH_M, ROAD, VERGE)
    t_cyl, cyl_part = _cylinder_hits(origin, dirs, world)
    t_box, box_part = _box_hits(origin, dirs, world)
    t = np.minimum(np.minimum(t_ground, t_cyl), t_box)
    part = np.where(t == t_box, box_part, np.where(t == t_cyl, cyl_part, ground_part))
    hit = np.isfinite(t) & (t <= max_range_m)
    t = np.where(hit, t + rng.normal(0.0, range_noise_m, len(t)), 0.0)
    xyz = np.where(hit[:, None], dirs * t[:, None], 0.0).astype(np.float32)
    return GridScan(xyz=xyz, part=np.where(hit, part, NONE), range_m=t)


def ego_path_x(scan_numbers: np.ndarray, *, speed_m_s: float = 4.0, period_s: float = 0.1) -> np.ndarray:
    """Ego x of scan n, driving along +x at `speed_m_s` (n * period_s seconds after the scene's start)."""
    return np.asarray(scan_numbers, dtype=np.float64) * speed_m_s * period_s


def raw_ids(part: np.ndarray, table: dict[int, tuple[int, ...]], rng: np.random.Generator) -> np.ndarray:
    """(N,) int64 raw label ids for parts: table[part][0] for 80% of a part's points, the table's other
    ids (uniformly) for the rest, so every id of the table appears in a scan of enough points."""
    out = np.zeros(len(part), np.int64)
    for kind, ids in table.items():
        rows = np.flatnonzero(part == kind)
        choice = np.where(rng.random(len(rows)) < 0.8, 0, rng.integers(1, max(len(ids), 2), len(rows)))
        out[rows] = np.asarray(ids)[np.minimum(choice, len(ids) - 1)]
    return out


def scene_scans(lidar: Lidar, numbers: Iterable[int], *, columns: int, key: Sequence[int],
                tags: tuple[int, int]) -> Iterator[SceneScan]:
    """The scans `numbers` of one scene, in that order: the world built from the seed [*key, tags[0]],
    scan n taken at `ego_path_x(n)` with the generator seeded [*key, n, tags[1]].

    Args:
        lidar: the sensor.
        numbers: the scan numbers.
        columns: firings per revolution.
        key: what makes the scene's seeds (the writer's seed, the scene's index, ...).
        tags: the writer's two seed tags, of the world and of a scan.
    """
    world = build_world(np.random.default_rng([*key, tags[0]]))
    for number in numbers:
        rng = np.random.default_rng([*key, number, tags[1]])
        ego_x = float(ego_path_x(np.array([number]))[0])
        grid = scan_world(world, ego_x=ego_x, sensor_height_m=lidar.height_m, elevations_deg=lidar.elevations_deg,
                          columns=columns, max_range_m=lidar.max_range_m, rng=rng)
        yield SceneScan(number=number, ego_x=ego_x, grid=grid, rng=rng)
