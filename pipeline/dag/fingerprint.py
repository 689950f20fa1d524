"""Fingerprints: a stable hash of everything that determines a (stage, unit) output.

fingerprint(stage, unit) = hash(stage name, stage version, its config slice, the fingerprints of its
inputs for that unit, the unit's sample tokens). It is computed from the recipe alone, before anything
runs, so a whole plan can be checked against the sidecars on disk in one pass; a change anywhere
upstream changes every fingerprint below it. An external input's fingerprint is its own
(`ExternalInput.fingerprint`): the pipeline's dataset input digests the table rows and the file
sizes and mtimes each unit reads (`superflow.pipeline.run.dataset_inputs`), so a repaired input re-runs its units.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import PurePath
from typing import Any

import numpy as np

from superflow.pipeline.dag.units import WorkUnit
from superflow.schemas.errors import ConfigError

FINGERPRINT_CHARS = 32  # 128 bits of sha256: collisions are not a practical concern


def canonical(value: Any) -> Any:
    """`value` as JSON-able data with one spelling per meaning (dataclasses and mappings become dicts,
    tuples lists, paths strings). Raises ConfigError for values with no stable spelling."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, (frozenset, set)):
        return sorted(canonical(v) for v in value)
    if isinstance(value, enum.Enum):
        return canonical(value.value)
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, np.generic):
        return canonical(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # JSON has no NaN/inf; a string keeps them distinct
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ConfigError(f"cannot fingerprint a config value of type {type(value).__name__}: {value!r}; use plain data or dataclasses")


def digest(payload: Any) -> str:
    """The hex fingerprint of `payload` (anything `canonical` accepts)."""
    text = json.dumps(canonical(payload), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:FINGERPRINT_CHARS]


def stage_fingerprint(
    *, name: str, version: int, config_slice: Mapping[str, Any], input_fingerprints: Mapping[str, str], unit: WorkUnit
) -> str:
    """The fingerprint of one stage's output for one unit."""
    return digest(
        {
            "stage": name,
            "version": version,
            "config": dict(config_slice),
            "inputs": dict(input_fingerprints),
            "samples": list(unit.samples),
        }
    )


def unit_fingerprint(unit: WorkUnit, salt: str = "") -> str:
    """A default fingerprint for an external input: the unit's id and sample tokens (plus a salt,
    for example a dataset version, that changes whenever the underlying data does)."""
    return digest({"unit": unit.unit_id, "samples": list(unit.samples), "salt": salt})


def config_slice(config: Any, keys: Sequence[str], *, stage: str) -> dict[str, Any]:
    """The values at dotted `keys` of `config` (a dataclass instance or a mapping, nested freely).

    Raises ConfigError naming the stage and the key when a key does not exist.
    """
    values: dict[str, Any] = {}
    for key in keys:
        node = config
        for depth, part in enumerate(key.split(".")):
            node = _child(node, part, key=key, stage=stage, at=".".join(key.split(".")[:depth]))
        values[key] = node
    return values


def _child(node: Any, part: str, *, key: str, stage: str, at: str) -> Any:
    if isinstance(node, Mapping):
        if part in node:
            return node[part]
        valid = list(node)
    elif dataclasses.is_dataclass(node) and not isinstance(node, type):
        names = [f.name for f in dataclasses.fields(node)]
        if part in names:
            return getattr(node, part)
        valid = names
    else:
        raise ConfigError(f"stage {stage!r} asks for config key {key!r}, but {at or 'the config'!r} is a value, not a section")
    raise ConfigError(f"stage {stage!r} asks for config key {key!r}, which does not exist; valid keys under {at or 'the top level'!r}: {', '.join(map(str, valid))}")
