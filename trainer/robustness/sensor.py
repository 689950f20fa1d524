"""Sensor failures that only remove points: beam missing, cross-sensor, incomplete echo (Robo3D).

Robo3D's nuScenes-C values are for the 32-beam HDL-32E. For another beam count R the same *share* of
beams is used (R/32 times as many beams; rings scaled by R/32), so SemanticKITTI's 64 beams lose the
same fraction as nuScenes' 32 do. This is our choice: ROBUSTNESS.md gives only the nuScenes rings.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import RING, Corrupted, CorruptionError, ScanContext, check_points, kept

NUSCENES_RINGS = 32


def _scale(context: ScanContext) -> int:
    if context.num_rings % NUSCENES_RINGS and context.num_rings != NUSCENES_RINGS:
        raise CorruptionError(f"ring-based corruptions support 32 or a multiple of 32 beams; got {context.num_rings}")
    return max(1, context.num_rings // NUSCENES_RINGS)


def beams_to_drop(rng: np.random.Generator, beams: int, context: ScanContext) -> NDArray[np.int64]:
    """The rings beam missing deletes: ``beams`` draws *with replacement* from rings 2..28 (Robo3D's
    ``np.random.choice(arange(2, 29), k)``), so fewer than ``beams`` distinct rings may go; on R beams
    ``beams * R/32`` draws from rings 2..R-4."""
    scale = _scale(context)
    return np.unique(rng.choice(np.arange(2, context.num_rings - 3), beams * scale))


def beam_missing(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
                 beams: int, context: ScanContext) -> Corrupted:
    """Delete every point of the rings `beams_to_drop` picks, labels included."""
    check_points(points, labels)
    drop = beams_to_drop(rng, beams, context)
    return kept(points, labels, ~np.isin(points[:, RING].astype(np.int64), drop))


def cross_sensor_rings(beams: int, context: ScanContext) -> NDArray[np.int64]:
    """The rings cross-sensor deletes (Robo3D on 32 beams): 8 -> arange(1, 32, 4); 16 -> the odd rings;
    24 -> arange(1, 32, 1.33).astype(int), which keeps 0, 5, 9, 13, 17, 21, 25, 29. On R = 32s beams
    ring r goes when r // s is one of those."""
    if beams == 8:
        base = np.arange(1, 32, 4)
    elif beams == 16:
        base = np.arange(1, 32, 2)
    elif beams == 24:
        base = np.arange(1, 32, 1.33).astype(np.int64)
    else:
        raise CorruptionError(f"cross-sensor drops 8, 16 or 24 of 32 beams; got {beams}")
    scale = _scale(context)
    return np.flatnonzero(np.isin(np.arange(context.num_rings) // scale, base))


def cross_sensor(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
                 beams: int, context: ScanContext) -> Corrupted:
    """A sparser sensor: delete the `cross_sensor_rings`, then keep every other remaining point (``[::2]``)."""
    check_points(points, labels)
    keep = np.flatnonzero(~np.isin(points[:, RING].astype(np.int64), cross_sensor_rings(beams, context)))
    return kept(points, labels, keep[::2])


def incomplete_echo(points: NDArray[np.float32], labels: NDArray[np.uint8], rng: np.random.Generator, *,
                    ratio: float, context: ScanContext) -> Corrupted:
    """Dark car paint returns no echo: for each vehicle class of ``context.echo_ids`` with more than 10
    points, delete ``int(n * ratio)`` of its n points at random."""
    check_points(points, labels)
    if not 0.0 <= ratio <= 1.0:
        raise CorruptionError(f"incomplete echo ratio must lie in [0, 1]; got {ratio}")
    keep = np.ones(points.shape[0], dtype=bool)
    for class_id in context.echo_ids:
        members = np.flatnonzero(labels == class_id)
        if members.size > 10:
            keep[rng.choice(members, int(members.size * ratio), replace=False)] = False
    return kept(points, labels, keep)
