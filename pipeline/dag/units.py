"""Work units: time-ordered chunks of one scene. Every stage runs once per unit.

A unit is small enough to hold in one worker's memory and large enough to amortise per-task costs;
keeping a unit inside one scene lets temporal stages (scene flow, neighbouring frames) see the
samples they need without reading another unit.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from superflow.pipeline.base.errors import StageError

# Stage and unit names end up in file names (`stages/<stage>/<unit>.npz`) and in dask keys.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class WorkUnit:
    """A time-ordered chunk of one scene. `unit_id` is `<scene>-<chunk index, 3 digits>`."""

    unit_id: str
    scene: str
    samples: tuple[str, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.unit_id, str) or not NAME_PATTERN.match(self.unit_id):
            raise StageError(f"work unit id {self.unit_id!r} must match {NAME_PATTERN.pattern} (it becomes a file name)")
        if not self.samples:
            raise StageError(f"work unit {self.unit_id!r} has no samples")
        if len(set(self.samples)) != len(self.samples):
            raise StageError(f"work unit {self.unit_id!r} lists a sample token twice")


def chunk_scene(scene: str, sample_tokens: Sequence[str], max_samples: int = 40) -> tuple[WorkUnit, ...]:
    """Split one scene's time-ordered sample tokens into units of at most `max_samples`."""
    if max_samples < 1:
        raise StageError(f"max_samples must be >= 1, got {max_samples}")
    tokens = tuple(sample_tokens)
    return tuple(
        WorkUnit(unit_id=f"{scene}-{i // max_samples:03d}", scene=scene, samples=tokens[i : i + max_samples])
        for i in range(0, len(tokens), max_samples)
    )


def make_units(scenes: Iterable[tuple[str, Sequence[str]]], max_samples: int = 40) -> tuple[WorkUnit, ...]:
    """Units of every `(scene name, time-ordered sample tokens)` pair, in the order given.

    Raises StageError when a scene name or a sample token appears twice, since either would make two
    units write the same files or one sample be processed twice.
    """
    units: list[WorkUnit] = []
    seen_scenes: set[str] = set()
    seen_tokens: set[str] = set()
    for scene, tokens in scenes:
        if scene in seen_scenes:
            raise StageError(f"scene {scene!r} is listed twice; give each scene's samples once")
        seen_scenes.add(scene)
        for unit in chunk_scene(scene, tokens, max_samples):
            repeated = seen_tokens.intersection(unit.samples)
            if repeated:
                raise StageError(f"sample token {sorted(repeated)[0]!r} belongs to more than one scene")
            seen_tokens.update(unit.samples)
            units.append(unit)
    return tuple(units)


def limit_units(units: Sequence[WorkUnit], limit: int | None) -> tuple[WorkUnit, ...]:
    """The first `limit` samples, in unit order; the last unit kept may be cut short.

    A cut unit keeps its id, but its fingerprints change (they cover the unit's sample tokens), so a
    later run without the limit recomputes it in full.
    """
    if limit is None:
        return tuple(units)
    if limit < 1:
        raise StageError(f"limit must be >= 1 sample, got {limit}")
    kept: list[WorkUnit] = []
    left = limit
    for unit in units:
        if left <= 0:
            break
        if len(unit.samples) <= left:
            kept.append(unit)
        else:
            kept.append(WorkUnit(unit_id=unit.unit_id, scene=unit.scene, samples=unit.samples[:left]))
        left -= len(unit.samples)
    return tuple(kept)
