"""Computed physics tables (fog's integral, snow's snowflakes), cached as versioned ``.npz`` files.

The tables are computed by the project from the physics (`fog.fog_table`, `snow.sample_snowflakes`),
never downloaded. They are written once under the cache folder, ``$SUPERFLOW_CACHE_DIR/robustness``
(default ``~/.cache/superflow/robustness``), with the table version and every parameter in the file
name; a change of the physics code bumps the version (`TABLE_VERSION`), so an old file is never read
for a new table. Files are published atomically, so two processes that race write the same content.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.atomic import atomic_path
from superflow.trainer.robustness.base import CorruptionError

logger = logging.getLogger(__name__)

TABLE_VERSION = 2
CACHE_ENV = "SUPERFLOW_CACHE_DIR"
_MEMORY: dict[Path, dict[str, NDArray[np.float64]]] = {}


def cache_dir() -> Path:
    """The folder the tables live in."""
    base = os.environ.get(CACHE_ENV)
    root = Path(base) if base else Path.home() / ".cache" / "superflow"
    return root / "robustness"


def cached_table(name: str, build: Callable[[], dict[str, NDArray[np.float64]]]) -> dict[str, NDArray[np.float64]]:
    """The arrays of table ``name`` (a file stem that spells out its parameters), built on first use.

    Kept in memory after the first read, so a scan-by-scan evaluation reads each file once.
    """
    path = cache_dir() / f"{name}_v{TABLE_VERSION}.npz"
    if path in _MEMORY:
        return _MEMORY[path]
    if path.is_file():
        try:
            with np.load(path) as data:
                arrays = {key: data[key] for key in data.files}
        except (OSError, ValueError) as error:
            raise CorruptionError(f"{path}: unreadable cached table ({error}); delete it and it is rebuilt") from error
    else:
        logger.info("computing %s (cached at %s)", name, path)
        arrays = build()
        with atomic_path(path) as tmp:
            with tmp.open("wb") as handle:
                np.savez(handle, **arrays)
    _MEMORY[path] = arrays
    return arrays
