"""Which adapters exist, and opening one from the `dataset` config: the one place that names them.

An adapter is opened once per process and kept while its index files are unchanged (reading the
tables of the full nuScenes takes seconds); the cache key holds the (size, mtime_ns) of those files,
so a long-lived worker (a dask distributed cluster, a test session) never serves tables that have
since been repaired.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.schemas.errors import ConfigError

@dataclass(frozen=True)
class AdapterEntry:
    """One adapter: its `dataset.name`, what it reads, and the index files its constructor reads
    (globs under the dataroot, `{version}` standing for `dataset.version`): when one of them changes,
    a cached adapter is opened again."""

    name: str
    description: str
    index_files: tuple[str, ...]


ADAPTERS: tuple[AdapterEntry, ...] = (
    AdapterEntry("nuscenes", "nuScenes v1.0 tables + lidarseg (and the synthetic world, written in that format)",
                 ("{version}/*.json",)),
    AdapterEntry("semantickitti", "SemanticKITTI sequences (velodyne, labels, calib, poses, times); camera-free",
                 ("sequences/*/calib.txt", "sequences/*/poses.txt", "sequences/*/times.txt",
                  "dataset/sequences/*/calib.txt", "dataset/sequences/*/poses.txt", "dataset/sequences/*/times.txt")),
)
ADAPTER_NAMES = tuple(entry.name for entry in ADAPTERS)


def index_signature(name: str, dataroot: str, version: str) -> tuple[tuple[str, int, int], ...]:
    """(file, size, mtime_ns) of the index files of adapter `name` (see `AdapterEntry`)."""
    entry = next((e for e in ADAPTERS if e.name == name), None)
    if entry is None:
        return ()
    out = []
    root = Path(dataroot)
    try:
        for pattern in entry.index_files:
            for path in sorted(root.glob(pattern.format(version=version))):
                st = path.stat()
                out.append((str(path.relative_to(root)), int(st.st_size), int(st.st_mtime_ns)))
    except (OSError, ValueError):
        return ()  # the adapter itself says what is wrong with the folder
    return tuple(out)


def open_adapter(name: str, dataroot: str, version: str, *, num_sweeps: int = 0, scenes: tuple[str, ...] = (),
                 split: str = "") -> DatasetAdapter:
    """The adapter `name` over `dataroot` (cached per process while its index files are unchanged).

    Raises:
        ConfigError: an unknown name, or a setting the dataset does not have.
        DatasetError: the folder is not such a dataset (the adapter's message names what is missing).
    """
    return _open(name, dataroot, version, num_sweeps, scenes, split, index_signature(name, dataroot, version))


@functools.lru_cache(maxsize=4)
def _open(name: str, dataroot: str, version: str, num_sweeps: int, scenes: tuple[str, ...], split: str,
          signature: Any) -> DatasetAdapter:
    if name == "nuscenes":
        from superflow.pipeline.datasets.nuscenes.adapter import NuScenesAdapter

        if split:
            raise ConfigError(f"dataset.split={split!r}: nuScenes splits are scene lists; give them as "
                              "dataset.scenes=[...] (docs/CONFIG.md) and leave dataset.split empty")
        return NuScenesAdapter(dataroot, version, num_sweeps=num_sweeps, scenes=scenes)
    if name == "semantickitti":
        from superflow.pipeline.datasets.semantickitti.adapter import SemanticKittiAdapter

        return SemanticKittiAdapter(dataroot, split=split, scenes=scenes)
    raise ConfigError(f"unknown dataset {name!r}; known datasets: {', '.join(ADAPTER_NAMES)}")
