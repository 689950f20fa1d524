"""Toy typed stage cores for the engine's tests (importable by module name for worker processes)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.dag import WorkUnit
from superflow.pipeline.base.errors import DataFileError


@dataclass(frozen=True)
class Scaled:
    values: np.ndarray
    label: str


@dataclass(frozen=True)
class ScaleSettings:
    factor: float
    bad: tuple[str, ...]


def load_value(unit: WorkUnit, token: str) -> np.ndarray:
    if token.endswith("x"):
        raise DataFileError(f"file of {token} is unreadable")
    return np.arange(int(token[1:].rstrip("x") or 0), int(token[1:].rstrip("x") or 0) + 3, dtype=np.float32)


def load_offset(unit: WorkUnit) -> float:
    return 100.0


def scale(value: np.ndarray, offset: float, settings: ScaleSettings) -> tuple[Scaled, float]:
    if settings.bad and str(int(value[0])) in settings.bad:
        raise DataFileError("cursed value")
    return Scaled(value * np.float32(settings.factor), f"x{settings.factor}"), float(value.sum() + offset)


def total(samples: tuple[str, ...], scaled: Mapping[str, Scaled], value: Mapping[str, np.ndarray]) -> dict[str, object]:
    return {"samples": list(samples), "sum": float(sum(scaled[t].values.sum() for t in samples)),
            "raw": float(sum(value[t].sum() for t in samples))}


def needs_settings_without_keys(value: np.ndarray, settings: ScaleSettings) -> np.ndarray:
    return value
