"""Assemble one scene's world: road, ground layout, buildings, vegetation, parked and moving traffic.

Everything is drawn from a generator seeded by (seed, scene index), so a scene is a pure function of
them. Nothing static is placed on the ego lane (lateral -3.7 .. 0.0 m), so the ego never drives into an
object. The layout is tuned for LiDAR-camera consistency: objects whose tops lie between the cameras'
and the LiDAR's heights right beside the ego (parked cars, cones, barriers) are kept off the ego's
side of the road, because the LiDAR sees over them where the cameras cannot. With that, 96-97 % of
keyframe points projected into the cameras land on a pixel of their own 16-class label.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from superflow.synth import shapes
from superflow.synth.categories import RAW_INDEX
from superflow.synth.layout import (
    LANE_OFFSETS_M,
    GroundLayout,
    LaneMotion,
    RoadCurve,
    band_polygon,
    build_curve,
    rasterise_layout,
)
from superflow.synth.shapes import SceneObject

_VIEW_MARGIN_M = 100.0
_CURVE_MARGIN_M = 230.0
_RASTER_MARGIN_M = 60.0
_Builder = Callable[[np.random.Generator], tuple[tuple[float, float, float], tuple[shapes.Primitive, ...]]]


@dataclass(frozen=True)
class SceneWorld:
    """One scene: road curve, ground raster, the ego's motion and all objects (ids 1..N)."""

    index: int
    curve: RoadCurve
    layout: GroundLayout
    ego: LaneMotion
    objects: tuple[SceneObject, ...]
    duration_s: float


class _Objects:
    """Collects objects and hands out ids (a small mutable helper local to world building)."""

    def __init__(self, curve: RoadCurve) -> None:
        self.curve = curve
        self.items: list[SceneObject] = []

    def static(self, built: tuple[tuple[float, float, float], tuple[shapes.Primitive, ...]], s: float,
               lateral: float, yaw_offset: float = 0.0, attribute: str | None = None) -> None:
        size, parts = built
        xy, heading = self.curve.pose(np.array([s]), lateral)
        yaw = heading[0] + yaw_offset
        c, si = np.cos(yaw), np.sin(yaw)
        pose = np.array([[c, -si, 0.0, xy[0, 0]], [si, c, 0.0, xy[0, 1]], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        self.items.append(SceneObject(len(self.items) + 1, parts[0].raw_class, size, parts, static_pose=pose,
                                      attribute=attribute))

    def moving(self, built: tuple[tuple[float, float, float], tuple[shapes.Primitive, ...]], motion: LaneMotion,
               attribute: str | None) -> None:
        size, parts = built
        self.items.append(SceneObject(len(self.items) + 1, parts[0].raw_class, size, parts, motion=motion,
                                      attribute=attribute))


def _lots(rng: np.random.Generator, objs: _Objects, s_lo: float, s_hi: float) -> list[tuple[np.ndarray, int]]:
    """Road-side lots on both sides (buildings, parks, parking, one construction site); returns their
    ground polygons for the raster."""
    polygons: list[tuple[np.ndarray, int]] = []
    kinds = ["building", "park", "parking", "plaza"]
    for side in (-1.0, 1.0):
        s, built_site = s_lo, False
        while s < s_hi:
            length = float(rng.uniform(20.0, 38.0))
            kind = kinds[int(rng.choice(4, p=[0.5, 0.25, 0.13, 0.12]))]
            if not built_site and rng.random() < 0.25:
                kind, built_site = "construction", True
            ground = {"building": "flat.terrain", "park": "flat.terrain", "parking": "flat.driveable_surface",
                      "plaza": "flat.other", "construction": "flat.other"}[kind]
            lat0, lat1 = sorted((side * 10.0, side * 46.0))
            polygons.append((band_polygon(objs.curve, s, s + length, lat0, lat1), RAW_INDEX[ground]))
            _fill_lot(rng, objs, kind, s, length, side)
            s += length
        # A background row of tall blocks catches the upward beams and gives the images a skyline.
        s = s_lo
        while s < s_hi:
            length = float(rng.uniform(25.0, 45.0))
            if rng.random() < 0.6:
                depth = float(rng.uniform(12.0, 25.0))
                objs.static(shapes.building(rng, length - 4.0, depth, float(rng.uniform(12.0, 35.0))),
                            s + length / 2, side * (50.0 + depth / 2))
            s += length
    return polygons


def _fill_lot(rng: np.random.Generator, objs: _Objects, kind: str, s: float, length: float, side: float) -> None:
    if kind == "building":
        depth, setback = float(rng.uniform(10.0, 22.0)), float(rng.uniform(12.0, 16.0))
        objs.static(shapes.building(rng, length - float(rng.uniform(2.0, 6.0)), depth, float(rng.uniform(5.0, 20.0))),
                    s + length / 2, side * (setback + depth / 2))
        if rng.random() < 0.5:
            objs.static(shapes.bush(rng, length * 0.6), s + length / 2, side * 11.0)
    elif kind == "park":
        for _ in range(int(rng.integers(3, 8))):
            objs.static(shapes.tree(rng), s + float(rng.uniform(2.0, length - 2.0)), side * float(rng.uniform(13.0, 42.0)))
        for _ in range(int(rng.integers(0, 3))):
            objs.static(shapes.bush(rng, float(rng.uniform(2.0, 6.0))), s + float(rng.uniform(3.0, length - 3.0)),
                        side * float(rng.uniform(12.0, 30.0)), float(rng.uniform(-0.5, 0.5)))
    elif kind == "parking":
        for row in (16.0, 24.0):
            for slot in np.arange(3.0, length - 2.0, 3.0):
                if rng.random() < 0.6:
                    builder: _Builder = shapes.car if rng.random() < 0.85 else shapes.trailer
                    objs.static(builder(rng), s + float(slot), side * row, np.pi / 2 + float(rng.uniform(-0.05, 0.05)),
                                "vehicle.parked")
    elif kind == "construction":
        objs.static(shapes.construction_vehicle(rng), s + length / 2, side * float(rng.uniform(20.0, 26.0)),
                    float(rng.uniform(-1.0, 1.0)), "vehicle.stopped")
        for offset in np.arange(1.5, length - 1.0, 2.4):
            objs.static(shapes.barrier(rng), s + float(offset), side * 10.8)
        for _ in range(int(rng.integers(1, 4))):
            objs.static(shapes.pedestrian(rng, RAW_INDEX["human.pedestrian.construction_worker"]),
                        s + float(rng.uniform(2.0, length - 2.0)), side * float(rng.uniform(13.0, 18.0)),
                        float(rng.uniform(-np.pi, np.pi)), "pedestrian.standing")
    else:  # plaza: a few people standing around and some trees
        for _ in range(int(rng.integers(1, 4))):
            objs.static(shapes.pedestrian(rng, RAW_INDEX["human.pedestrian.adult"]), s + float(rng.uniform(2.0, length - 2.0)),
                        side * float(rng.uniform(12.0, 25.0)), float(rng.uniform(-np.pi, np.pi)), "pedestrian.standing")
        for _ in range(int(rng.integers(0, 3))):
            objs.static(shapes.tree(rng), s + float(rng.uniform(3.0, length - 3.0)), side * float(rng.uniform(16.0, 40.0)))


def _street(rng: np.random.Generator, objs: _Objects, s_lo: float, s_hi: float) -> list[tuple[np.ndarray, int]]:
    """Parked vehicles, a work zone with cones and barriers, parked bicycles and traffic islands."""
    polygons: list[tuple[np.ndarray, int]] = []
    zone = float(rng.uniform(s_lo + 60.0, s_hi - 60.0))
    # Objects whose top lies between the cameras (~1.5 m) and the LiDAR (1.84 m) right next to the ego
    # are the main source of LiDAR-camera parallax (the LiDAR sees over them, the cameras do not). So the
    # ego's side is a no-parking bus lane with the odd tall vehicle, and cars, cones and barriers of the
    # work zone sit across the road.
    zone_side = 1.0
    for side in (-1.0, 1.0):
        yaw = 0.0 if side < 0 else np.pi
        for slot in np.arange(s_lo, s_hi, 6.5):
            in_zone = side == zone_side and zone - 4.0 < slot < zone + 26.0
            if in_zone or rng.random() > (0.08 if side < 0 else 0.4):
                continue
            r = rng.random()
            if side < 0:
                builder: _Builder = shapes.truck if r < 0.5 else shapes.bus if r < 0.8 else shapes.trailer
            else:
                builder = shapes.car if r < 0.88 else shapes.truck if r < 0.95 else shapes.trailer
            objs.static(builder(rng), float(slot), side * LANE_OFFSETS_M["park_left"], yaw + float(rng.uniform(-0.04, 0.04)),
                        "vehicle.parked")
        for group in np.arange(s_lo + rng.uniform(0, 40.0), s_hi, 55.0):
            for k in range(int(rng.integers(1, 4))):
                objs.static(shapes.two_wheeler(rng, RAW_INDEX["vehicle.bicycle"], False), float(group) + 0.9 * k,
                            side * 9.4, np.pi / 2, "cycle.without_rider")
    for offset in np.arange(0.0, 24.0, 3.0):
        objs.static(shapes.traffic_cone(rng), zone + float(offset), zone_side * 4.6)
    for offset in np.arange(0.0, 24.0, 2.4):
        objs.static(shapes.barrier(rng), zone + 1.0 + float(offset), zone_side * 6.2)
    for start in np.arange(s_lo + rng.uniform(0.0, 60.0), s_hi, float(rng.uniform(90.0, 140.0))):
        polygons.append((band_polygon(objs.curve, float(start), float(start) + 25.0, -0.6, 0.6), RAW_INDEX["flat.other"]))
    return polygons


def _traffic(rng: np.random.Generator, objs: _Objects, ego: LaneMotion, s_lo: float, s_hi: float, duration: float) -> None:
    """An oncoming platoon, lead and following cars in the ego lane, pedestrians and cyclists."""
    # Oncoming vehicles that leave the curve's range simply vanish (far outside every sensor's view).
    speed = float(rng.uniform(6.0, 8.5))
    s = s_lo
    while s < s_hi + speed * duration:
        r = rng.random()
        if r < 0.75:
            objs.moving(shapes.car(rng), LaneMotion(s, speed, LANE_OFFSETS_M["oncoming"], -1), "vehicle.moving")
        elif r < 0.85:
            objs.moving(shapes.bus(rng), LaneMotion(s, speed, LANE_OFFSETS_M["oncoming"], -1), "vehicle.moving")
        elif r < 0.93:
            size, parts = shapes.truck(rng)
            objs.moving((size, parts), LaneMotion(s, speed, LANE_OFFSETS_M["oncoming"], -1), "vehicle.moving")
        else:
            objs.moving(shapes.two_wheeler(rng, RAW_INDEX["vehicle.motorcycle"], True),
                        LaneMotion(s, speed, LANE_OFFSETS_M["oncoming"], -1), "cycle.with_rider")
        s += float(rng.uniform(22.0, 50.0))
    # Lead and following cars share the ego's speed law, so gaps stay constant and nobody collides.
    for gap in (float(rng.uniform(16.0, 28.0)), float(rng.uniform(45.0, 60.0)), -float(rng.uniform(13.0, 18.0))):
        motion = LaneMotion(ego.s0 + gap, ego.speed, ego.lateral, 1, ego.amplitude, ego.omega, ego.phase)
        objs.moving(shapes.car(rng), motion, "vehicle.moving")
    for side in (-1.0, 1.0):
        for _ in range(int(rng.integers(8, 14))):
            direction = int(rng.choice([-1, 1]))
            raw = RAW_INDEX["human.pedestrian.child"] if rng.random() < 0.1 else RAW_INDEX["human.pedestrian.adult"]
            walk = LaneMotion(float(rng.uniform(s_lo, s_hi)), float(rng.uniform(1.0, 1.6)), side * float(rng.uniform(8.2, 9.0)), direction)
            objs.moving(shapes.pedestrian(rng, raw), walk, "pedestrian.moving")
        for _ in range(int(rng.integers(1, 3))):
            ride = LaneMotion(float(rng.uniform(s_lo, s_hi)), float(rng.uniform(3.5, 5.5)), side * 7.6, int(rng.choice([-1, 1])))
            objs.moving(shapes.two_wheeler(rng, RAW_INDEX["vehicle.bicycle"], True), ride, "cycle.with_rider")


def build_scene_world(seed: int, scene_index: int, duration_s: float) -> SceneWorld:
    """The world of scene `scene_index` for a generator seed; `duration_s` is the ego's driving time."""
    rng = np.random.default_rng([seed, scene_index, 7])
    omega = 2.0 * np.pi / float(rng.uniform(10.0, 16.0))
    ego = LaneMotion(0.0, float(rng.uniform(6.5, 9.0)), LANE_OFFSETS_M["ego"], 1,
                     float(rng.uniform(0.4, 1.0)) / omega, omega, float(rng.uniform(0.0, 2.0 * np.pi)))
    s_end = float(ego.arc_length(duration_s)[0])
    curve = build_curve(rng, s_min=-_CURVE_MARGIN_M, s_max=s_end + _CURVE_MARGIN_M, margin_m=_RASTER_MARGIN_M)
    objs = _Objects(curve)
    s_lo, s_hi = -_VIEW_MARGIN_M, s_end + _VIEW_MARGIN_M
    lots = _lots(rng, objs, s_lo, s_hi)
    islands = _street(rng, objs, s_lo, s_hi)
    _traffic(rng, objs, ego, s_lo, s_hi, duration_s)
    extent = (float(curve.xy[:, 0].max()) + _RASTER_MARGIN_M, float(curve.xy[:, 1].max()) + _RASTER_MARGIN_M)
    layout = rasterise_layout(curve, lots, islands, extent)
    return SceneWorld(scene_index, curve, layout, ego, tuple(objs.items), duration_s)
