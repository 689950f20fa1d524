"""The eight nuScenes-C corruptions at three severities, as one explicit table, and how to pick them.

Values are Robo3D's nuScenes-C (`../shared/ROBUSTNESS.md`). Two are not in the public code and are our
choice:

* motion blur moderate / heavy: trans_std 0.25 / 0.3 m. nuScenes-C's light level (0.2) equals
  SemanticKITTI-C's, so SemanticKITTI-C's moderate and heavy (0.25, 0.3) are taken as they are.
* crosstalk moderate / heavy: 0.04 / 0.05 of the points. SemanticKITTI-C goes 0.006 / 0.008 / 0.01
  (x 1, 4/3, 5/3); nuScenes-C's light is 0.03, so the same steps give 0.04 and 0.05.

A spec string picks entries: ``all`` (8 x 3), or comma-separated ``name[:severity]`` where severity is
``light|moderate|heavy`` or ``1|2|3`` (no severity: all three), e.g. ``fog,snow:heavy,beam_missing:1``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.robustness.base import Corrupted, CorruptionError, ScanContext
from superflow.trainer.robustness.fog import fog
from superflow.trainer.robustness.noise import crosstalk, motion_blur
from superflow.trainer.robustness.sensor import beam_missing, cross_sensor, incomplete_echo
from superflow.trainer.robustness.snow import snow
from superflow.trainer.robustness.wet_ground import wet_ground

SEVERITIES: tuple[str, ...] = ("light", "moderate", "heavy")
DEFAULT_SEED = 1205  # Robo3D's np.random.seed

CorruptFn = Callable[..., Corrupted]


@dataclass(frozen=True)
class Corruption:
    """One corruption: its name, the paper table's column, the function and its parameters per severity."""

    name: str
    column: str
    apply: CorruptFn
    levels: tuple[Mapping[str, float], Mapping[str, float], Mapping[str, float]]
    chosen: tuple[str, ...] = ()  # severities whose values are ours, not Robo3D's


CORRUPTIONS: tuple[Corruption, ...] = (
    Corruption("fog", "Fog", fog, ({"beta": 0.008}, {"beta": 0.05}, {"beta": 0.2})),
    Corruption("wet_ground", "Rain", wet_ground, ({"water_height": 0.0002, "noise_floor": 0.2},
                                                  {"water_height": 0.001, "noise_floor": 0.3},
                                                  {"water_height": 0.0012, "noise_floor": 0.7})),
    Corruption("snow", "Snow", snow, ({"snowfall": 0.5, "velocity": 2.0}, {"snowfall": 1.0, "velocity": 1.6},
                                      {"snowfall": 2.5, "velocity": 1.6})),
    Corruption("motion_blur", "Blur", motion_blur, ({"trans_std": 0.2}, {"trans_std": 0.25}, {"trans_std": 0.3}),
               chosen=("moderate", "heavy")),
    Corruption("beam_missing", "Beam", beam_missing, ({"beams": 8}, {"beams": 16}, {"beams": 24})),
    Corruption("crosstalk", "Cross", crosstalk, ({"fraction": 0.03}, {"fraction": 0.04}, {"fraction": 0.05}),
               chosen=("moderate", "heavy")),
    Corruption("incomplete_echo", "Echo", incomplete_echo, ({"ratio": 0.75}, {"ratio": 0.85}, {"ratio": 0.95})),
    Corruption("cross_sensor", "Sensor", cross_sensor, ({"beams": 8}, {"beams": 16}, {"beams": 24})),
)
NAMES: tuple[str, ...] = tuple(c.name for c in CORRUPTIONS)


def corruption(name: str) -> Corruption:
    """The table entry ``name``; CorruptionError naming the known ones otherwise."""
    for entry in CORRUPTIONS:
        if entry.name == name:
            return entry
    raise CorruptionError(f"unknown corruption {name!r}; known: {', '.join(NAMES)}")


def severity_name(text: str) -> str:
    """``light|moderate|heavy`` or ``1|2|3`` -> the severity's name."""
    value = text.strip().lower()
    if value in SEVERITIES:
        return value
    if value in ("1", "2", "3"):
        return SEVERITIES[int(value) - 1]
    raise CorruptionError(f"unknown severity {text!r}; use one of {', '.join(SEVERITIES)} or 1, 2, 3")


def parse_spec(spec: str) -> tuple[tuple[str, str], ...]:
    """(corruption, severity) pairs of a spec string (module docstring), in table order, no duplicates."""
    text = spec.strip()
    if not text:
        raise CorruptionError("empty corruption spec; pass `all` or e.g. fog,snow:heavy")
    wanted: set[tuple[str, str]] = set()
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, _, level = item.partition(":")
        names = NAMES if name.strip() == "all" else (corruption(name.strip()).name,)
        levels = (severity_name(level),) if level else SEVERITIES
        wanted.update((n, s) for n in names for s in levels)
    return tuple((n, s) for n in NAMES for s in SEVERITIES if (n, s) in wanted)


def scan_seed(seed: int, name: str, severity: str, token: str) -> int:
    """The seed of one scan's corruption: the same for a scan whether it is scored or voted with."""
    digest = hashlib.sha256(f"{seed}/{name}/{severity}/{token}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def corrupt(points: NDArray[np.float32], labels: NDArray[np.uint8], *, name: str, severity: str,
            context: ScanContext, rng: np.random.Generator) -> Corrupted:
    """Apply table entry (name, severity) to one scan."""
    entry = corruption(name)
    params: dict[str, Any] = dict(entry.levels[SEVERITIES.index(severity_name(severity))])
    return entry.apply(np.asarray(points, dtype=np.float32), np.asarray(labels, dtype=np.uint8), rng,
                       context=context, **params)


def describe_entries(entries: Sequence[tuple[str, str]]) -> str:
    """What was run, in words: ``fog, crosstalk at moderate`` when every corruption ran at the same
    severities, else each with its own: ``fog (light, moderate, heavy), snow (heavy)``."""
    levels: dict[str, list[str]] = {}
    for name, severity in entries:
        levels.setdefault(name, []).append(severity)
    ordered = {name: [s for s in SEVERITIES if s in found] for name, found in levels.items()}
    words = {name: name.replace("_", " ") for name in ordered}
    shared = {tuple(found) for found in ordered.values()}
    if len(shared) == 1:
        return f"{', '.join(words.values())} at {', '.join(next(iter(shared)))}"
    return ", ".join(f"{words[name]} ({', '.join(found)})" for name, found in ordered.items())
