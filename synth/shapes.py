"""Objects of the synthetic world: primitives (box, vertical cylinder, ellipsoid) grouped into objects.

An object has its own frame: x forward (length), y left (width), z up, origin at the centre of its
footprint on the ground. Its annotation box is `size_lwh` centred above that origin. Each builder takes
a random generator and returns the object's primitives, so appearance varies per instance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.synth.categories import RAW_INDEX
from superflow.synth.layout import LaneMotion, RoadCurve
from superflow.pipeline.base.geometry import transform_from
from superflow.synth.transforms import rotation_z

BOX, CYLINDER, ELLIPSOID = 0, 1, 2
# Texture kinds; the renderer's shading looks them up.
PLAIN, NOISE, WINDOWS, FOLIAGE, STRIPES = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class Primitive:
    """One solid in its object's frame. `half_extent` (3,) metres: box half sizes; cylinder (r, r, half
    height) about the local z axis; ellipsoid semi-axes. `albedo` is linear RGB in [0, 1]."""

    kind: int
    object_from_primitive: np.ndarray
    half_extent: tuple[float, float, float]
    raw_class: int
    albedo: tuple[float, float, float]
    texture: int


@dataclass(frozen=True)
class SceneObject:
    """A rigid object: static (`static_pose`, global_from_object (4, 4)) or lane-following (`motion`).
    `object_id` >= 1 is unique in its scene (0 is the ground and the sky in the instance maps)."""

    object_id: int
    raw_class: int
    size_lwh: tuple[float, float, float]
    primitives: tuple[Primitive, ...]
    motion: LaneMotion | None = None
    static_pose: np.ndarray | None = None
    attribute: str | None = None

    def global_from_object(self, curve: RoadCurve, t: float) -> np.ndarray:
        """(4, 4) float64 pose at scene time `t` seconds."""
        if self.motion is not None:
            return self.motion.global_from_object(curve, t)
        return self.static_pose  # type: ignore[return-value]


def _part(kind: int, centre: tuple[float, float, float], half: tuple[float, float, float], raw_class: int,
          albedo: tuple[float, float, float], texture: int = PLAIN, yaw: float = 0.0) -> Primitive:
    return Primitive(kind, transform_from(rotation_z(yaw), centre), half, raw_class, albedo, texture)


def _pick(rng: np.random.Generator, palette: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    base = np.asarray(palette[int(rng.integers(len(palette)))])
    return tuple(float(v) for v in np.clip(base * rng.uniform(0.85, 1.15), 0.02, 1.0))  # type: ignore[return-value]


_CAR_PAINT = [(0.7, 0.08, 0.06), (0.1, 0.2, 0.55), (0.85, 0.85, 0.85), (0.08, 0.08, 0.09), (0.55, 0.56, 0.58),
              (0.15, 0.35, 0.2), (0.75, 0.6, 0.2)]
_GLASS = (0.06, 0.08, 0.12)
_CLOTHES = [(0.1, 0.1, 0.3), (0.6, 0.1, 0.1), (0.2, 0.2, 0.2), (0.8, 0.7, 0.5), (0.15, 0.4, 0.5), (0.5, 0.5, 0.55)]
_SKIN = (0.8, 0.6, 0.45)
_FACADES = [(0.78, 0.7, 0.55), (0.6, 0.3, 0.22), (0.62, 0.62, 0.64), (0.88, 0.86, 0.8), (0.45, 0.5, 0.6)]


def car(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A car: body box plus a glazed cabin box."""
    length, width, height = rng.uniform(4.2, 4.9), rng.uniform(1.8, 2.0), rng.uniform(1.45, 1.75)
    paint, c = _pick(rng, _CAR_PAINT), RAW_INDEX["vehicle.car"]
    body_h = 0.55 * height
    parts = (
        _part(BOX, (0.0, 0.0, 0.15 + body_h / 2), (length / 2, width / 2, body_h / 2), c, paint, NOISE),
        _part(BOX, (-0.08 * length, 0.0, 0.15 + body_h + (height - 0.15 - body_h) / 2),
              (0.28 * length, 0.46 * width, (height - 0.15 - body_h) / 2), c, _GLASS),
    )
    return (length, width, height), parts


def truck(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A rigid truck: cab in front of a cargo box."""
    length, width, height = rng.uniform(6.5, 9.0), 2.5, rng.uniform(2.8, 3.4)
    c, cab_len = RAW_INDEX["vehicle.truck"], 2.0
    parts = (
        _part(BOX, (length / 2 - cab_len / 2, 0.0, 1.35), (cab_len / 2, width / 2, 1.2), c, _pick(rng, _CAR_PAINT)),
        # The cargo box reaches down to 0.25 m: a tall gap under a truck beside the ego would show the
        # LiDAR ground that the cameras cannot see (and vice versa).
        _part(BOX, (-cab_len / 2 + 0.1, 0.0, 0.25 + (height - 0.25) / 2),
              ((length - cab_len - 0.2) / 2, width / 2, (height - 0.25) / 2), c, (0.85, 0.85, 0.82), NOISE),
    )
    return (length, width, height), parts


def bus(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A rigid bus: one tall box with a dark window band."""
    length, width, height = rng.uniform(10.5, 12.5), 2.6, rng.uniform(3.1, 3.4)
    c, colour = RAW_INDEX["vehicle.bus.rigid"], _pick(rng, [(0.9, 0.75, 0.1), (0.75, 0.12, 0.1), (0.15, 0.3, 0.7)])
    parts = (
        _part(BOX, (0.0, 0.0, 0.3 + (height - 0.3) / 2), (length / 2, width / 2, (height - 0.3) / 2), c, colour, NOISE),
        _part(BOX, (0.0, 0.0, 0.62 * height), (length / 2 - 0.3, width / 2 + 0.02, 0.16 * height), c, _GLASS),
    )
    return (length, width, height), parts


def trailer(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A box trailer raised on a chassis."""
    length, width, height = rng.uniform(8.0, 12.0), 2.5, rng.uniform(3.3, 3.9)
    c = RAW_INDEX["vehicle.trailer"]
    parts = (
        _part(BOX, (0.0, 0.0, 1.0 + (height - 1.0) / 2), (length / 2, width / 2, (height - 1.0) / 2), c,
              _pick(rng, [(0.8, 0.8, 0.8), (0.55, 0.6, 0.65), (0.7, 0.3, 0.15)]), STRIPES),
        _part(BOX, (0.0, 0.0, 0.6), (0.45 * length, width / 2 - 0.15, 0.4), c, (0.1, 0.1, 0.1)),
    )
    return (length, width, height), parts


def construction_vehicle(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """An excavator-like machine: tracks, a cab and a boom."""
    c, yellow = RAW_INDEX["vehicle.construction"], (0.95, 0.72, 0.08)
    parts = (
        _part(BOX, (0.0, 0.0, 0.5), (2.4, 1.5, 0.5), c, (0.15, 0.15, 0.15), NOISE),
        _part(BOX, (-0.6, 0.0, 1.85), (1.6, 1.3, 0.85), c, yellow, NOISE),
        _part(BOX, (1.9, 0.0, 2.2), (1.4, 0.3, 0.35), c, yellow, yaw=rng.uniform(-0.3, 0.3)),
    )
    return (6.6, 3.0, 2.7), parts


def pedestrian(rng: np.random.Generator, raw_class: int) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A person: legs-and-torso cylinder and a head ellipsoid."""
    height = rng.uniform(1.2, 1.45) if raw_class == RAW_INDEX["human.pedestrian.child"] else rng.uniform(1.6, 1.9)
    clothes = (0.95, 0.55, 0.1) if raw_class == RAW_INDEX["human.pedestrian.construction_worker"] else _pick(rng, _CLOTHES)
    body = height - 0.25
    parts = (
        _part(CYLINDER, (0.0, 0.0, body / 2), (0.26, 0.26, body / 2), raw_class, clothes, NOISE),
        _part(ELLIPSOID, (0.0, 0.0, body + 0.12), (0.13, 0.13, 0.14), raw_class, _SKIN),
    )
    return (0.7, 0.7, height), parts


def two_wheeler(rng: np.random.Generator, raw_class: int, with_rider: bool) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A bicycle or motorcycle (frame box), with its rider as part of the same object when ridden."""
    motorcycle = raw_class == RAW_INDEX["vehicle.motorcycle"]
    length, width = (2.1, 0.8) if motorcycle else (1.75, 0.6)
    colour = _pick(rng, _CAR_PAINT if motorcycle else [(0.1, 0.1, 0.1), (0.7, 0.1, 0.1), (0.2, 0.3, 0.6)])
    frame_h = 1.1 if motorcycle else 1.0
    parts = [_part(BOX, (0.0, 0.0, frame_h / 2), (length / 2, width / 2, frame_h / 2), raw_class, colour, NOISE)]
    height = frame_h
    if with_rider:
        parts.append(_part(CYLINDER, (-0.15, 0.0, frame_h + 0.35), (0.25, 0.25, 0.35), raw_class, _pick(rng, _CLOTHES)))
        parts.append(_part(ELLIPSOID, (-0.1, 0.0, frame_h + 0.85), (0.14, 0.14, 0.15), raw_class, (0.2, 0.2, 0.2)))
        height = frame_h + 1.0
    return (length, width, height), tuple(parts)


def barrier(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A concrete/plastic road barrier segment (striped)."""
    length = rng.uniform(1.8, 2.4)
    colour = _pick(rng, [(0.9, 0.9, 0.88), (0.85, 0.2, 0.1)])
    return (length, 0.5, 1.0), (_part(BOX, (0.0, 0.0, 0.5), (length / 2, 0.25, 0.5), RAW_INDEX["movable_object.barrier"], colour, STRIPES),)


def traffic_cone(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A traffic cone: a wide base and a narrower top section."""
    c, orange = RAW_INDEX["movable_object.trafficcone"], (1.0, 0.42, 0.05)
    parts = (
        _part(CYLINDER, (0.0, 0.0, 0.25), (0.22, 0.22, 0.25), c, orange),
        _part(CYLINDER, (0.0, 0.0, 0.7), (0.13, 0.13, 0.2), c, (0.95, 0.95, 0.95)),
    )
    return (0.45, 0.45, 0.9), parts


def building(rng: np.random.Generator, length: float, depth: float, height: float) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A building block with a window texture and sometimes a set-back upper storey."""
    c, facade = RAW_INDEX["static.manmade"], _pick(rng, _FACADES)
    parts = [_part(BOX, (0.0, 0.0, height / 2), (length / 2, depth / 2, height / 2), c, facade, WINDOWS)]
    if rng.random() < 0.4:
        top = rng.uniform(3.0, 6.0)
        parts.append(_part(BOX, (0.0, 0.0, height + top / 2), (0.35 * length, 0.35 * depth, top / 2), c, facade, WINDOWS))
    return (length, depth, height), tuple(parts)


def tree(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A tree: trunk cylinder under an ellipsoid crown (both vegetation, as in nuScenes-lidarseg)."""
    c = RAW_INDEX["static.vegetation"]
    trunk_h, crown_r = rng.uniform(2.0, 3.2), rng.uniform(1.8, 3.2)
    crown_h = crown_r * rng.uniform(0.8, 1.3)
    parts = (
        _part(CYLINDER, (0.0, 0.0, trunk_h / 2 + 0.2), (0.32, 0.32, trunk_h / 2 + 0.2), c, (0.33, 0.24, 0.15), NOISE),
        _part(ELLIPSOID, (0.0, 0.0, trunk_h + crown_h * 0.8), (crown_r, crown_r, crown_h), c,
              _pick(rng, [(0.16, 0.4, 0.12), (0.22, 0.45, 0.15), (0.12, 0.32, 0.1)]), FOLIAGE),
    )
    return (2 * crown_r, 2 * crown_r, trunk_h + 1.8 * crown_h), parts


def bush(rng: np.random.Generator, length: float) -> tuple[tuple[float, float, float], tuple[Primitive, ...]]:
    """A hedge: a long low ellipsoid of vegetation."""
    height = rng.uniform(0.9, 1.6)
    return (length, 1.4, height), (_part(ELLIPSOID, (0.0, 0.0, height * 0.45), (length / 2, 0.7, height * 0.55),
                                         RAW_INDEX["static.vegetation"], (0.15, 0.38, 0.12), FOLIAGE),)
