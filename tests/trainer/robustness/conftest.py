"""Hand-made ring scans with known answers, and a private table cache for the robustness tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.trainer.robustness.base import ScanContext
from superflow.trainer.robustness.cache import CACHE_ENV

RINGS = 32
AZIMUTHS = 60
ROAD, CAR, BUS, POLE = 1, 2, 3, 4


@pytest.fixture(autouse=True, scope="session")
def table_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every test computes its fog and snow tables into one session folder, never the user's cache."""
    folder = tmp_path_factory.mktemp("robustness_cache")
    patch = pytest.MonkeyPatch()
    patch.setenv(CACHE_ENV, str(folder))
    yield folder
    patch.undo()


def ring_scan(rings: int = RINGS, azimuths: int = AZIMUTHS, *, distance: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """(rings * azimuths, 5) points, ring-major: ring k at elevation -25 + k deg, ``distance`` metres away;
    intensity 10 + ring; labels: rings 0..9 road, azimuths 0..19 of the other rings car, the rest pole."""
    ring, column = np.meshgrid(np.arange(rings), np.arange(azimuths), indexing="ij")
    elevation = np.deg2rad(-25.0 + ring)
    azimuth = 2 * np.pi * column / azimuths - np.pi
    x = distance * np.cos(elevation) * np.cos(azimuth)
    y = distance * np.cos(elevation) * np.sin(azimuth)
    z = distance * np.sin(elevation)
    points = np.stack([x, y, z, 10.0 + ring, ring], axis=-1).reshape(-1, 5).astype(np.float32)
    labels = np.where(ring < 10, ROAD, np.where(column < 20, CAR, POLE)).astype(np.uint8).ravel()
    return points, labels


def context(rings: int = RINGS, *, min_ground_points: int = 10) -> ScanContext:
    """Road is ground; car and bus are the incomplete-echo classes."""
    return ScanContext(num_rings=rings, ground_ids=(ROAD,), echo_ids=(CAR, BUS), min_ground_points=min_ground_points)
