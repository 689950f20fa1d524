"""The scene's primitives at one instant: static ones once per scene, moving ones at each timestamp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.synth.raycast import PrimitiveArrays, box_corners
from superflow.synth.shapes import SceneObject
from superflow.synth.world import SceneWorld


@dataclass(frozen=True)
class ObjectTable:
    """Primitives of a group of objects in their objects' frames: `owner` (P,) int64 is the position of
    each primitive's object in `objects`; other fields as in PrimitiveArrays, local to the object."""

    objects: tuple[SceneObject, ...]
    owner: np.ndarray
    object_from_primitive: np.ndarray
    prims: PrimitiveArrays


def object_table(objects: tuple[SceneObject, ...]) -> ObjectTable:
    """Flatten the primitives of `objects` into arrays (poses still relative to each object)."""
    parts = [(k, p) for k, obj in enumerate(objects) for p in obj.primitives]
    owner = np.array([k for k, _ in parts], dtype=np.int64)
    object_from_primitive = np.array([p.object_from_primitive for _, p in parts]).reshape(-1, 4, 4)
    half = np.array([p.half_extent for _, p in parts], dtype=np.float64).reshape(-1, 3)
    prims = PrimitiveArrays(
        kind=np.array([p.kind for _, p in parts], dtype=np.int8),
        world_from_local=object_from_primitive,
        half_extent=half,
        raw_class=np.array([p.raw_class for _, p in parts], dtype=np.uint8),
        instance=np.array([objects[k].object_id for k, _ in parts], dtype=np.uint16),
        albedo=np.array([p.albedo for _, p in parts], dtype=np.float32).reshape(-1, 3),
        texture=np.array([p.texture for _, p in parts], dtype=np.int8),
        corners=np.zeros((len(parts), 8, 3)),
    )
    return ObjectTable(objects, owner, object_from_primitive, prims)


def place(table: ObjectTable, global_from_object: np.ndarray, keep: np.ndarray | None = None) -> PrimitiveArrays:
    """World-frame primitives for objects posed by (N, 4, 4) `global_from_object`; `keep` (N,) bool drops objects."""
    world_from_local = global_from_object[table.owner] @ table.object_from_primitive
    rows = np.ones(len(table.owner), dtype=bool) if keep is None else keep[table.owner]
    p = table.prims
    return PrimitiveArrays(
        kind=p.kind[rows], world_from_local=world_from_local[rows], half_extent=p.half_extent[rows],
        raw_class=p.raw_class[rows], instance=p.instance[rows], albedo=p.albedo[rows], texture=p.texture[rows],
        corners=box_corners(world_from_local[rows], p.half_extent[rows]),
    )


def concat(a: PrimitiveArrays, b: PrimitiveArrays) -> PrimitiveArrays:
    """Both sets of primitives in one (a first)."""
    return PrimitiveArrays(*(np.concatenate([getattr(a, f), getattr(b, f)]) for f in PrimitiveArrays.__dataclass_fields__))


@dataclass(frozen=True)
class SceneSnapshotter:
    """Evaluates a scene's primitives at any time; static primitives are placed once."""

    world: SceneWorld
    static: PrimitiveArrays
    moving: ObjectTable

    def at(self, t: float) -> PrimitiveArrays:
        """All primitives at scene time `t` seconds; moving objects outside the road curve's range vanish."""
        objects = self.moving.objects
        if not objects:
            return self.static
        curve = self.world.curve
        poses = np.array([obj.global_from_object(curve, t) for obj in objects])
        arc = np.array([obj.motion.arc_length(t)[0] for obj in objects if obj.motion is not None])
        keep = (arc >= curve.s_min) & (arc <= curve.s_max)
        return concat(self.static, place(self.moving, poses, keep))


def snapshotter(world: SceneWorld) -> SceneSnapshotter:
    """Prepare the static primitives of `world` and the table of its moving ones."""
    statics = tuple(o for o in world.objects if o.motion is None)
    moving = tuple(o for o in world.objects if o.motion is not None)
    table = object_table(statics)
    poses = np.array([o.static_pose for o in statics]).reshape(-1, 4, 4)
    return SceneSnapshotter(world, place(table, poses), object_table(moving))
