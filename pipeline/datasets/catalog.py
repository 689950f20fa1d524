"""Which adapters exist, and opening one from the `dataset` config: the one place that names them.

An adapter is opened once per process and kept while its index files are unchanged (reading the
tables of the full nuScenes takes seconds); the cache key holds the (size, mtime_ns) of those files,
so a long-lived worker (a dask distributed cluster, a test session) never serves tables that have
since been repaired.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import Any

from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.schemas.errors import ConfigError

# (name, what it reads, its layout): the `dataset.name` values. Training shards need cameras.
ADAPTERS: tuple[tuple[str, str], ...] = (
    ("nuscenes", "nuScenes v1.0 tables + lidarseg (and the synthetic world, written in that format)"),
    ("semantickitti", "SemanticKITTI sequences (velodyne, labels, calib, poses, times); camera-free"),
)
ADAPTER_NAMES = tuple(name for name, _ in ADAPTERS)


def _stats(folder: Path, suffixes: tuple[str, ...]) -> tuple[tuple[str, int, int], ...]:
    out = []
    for root, _, files in os.walk(folder):
        if root.count(os.sep) - str(folder).count(os.sep) > 2:
            continue
        for name in sorted(files):
            if name.endswith(suffixes):
                st = os.stat(os.path.join(root, name))
                out.append((os.path.relpath(os.path.join(root, name), folder), int(st.st_size), int(st.st_mtime_ns)))
    return tuple(sorted(out))


def index_signature(name: str, dataroot: str, version: str) -> tuple[tuple[str, int, int], ...]:
    """(file, size, mtime_ns) of the files an adapter indexes when it opens (not the data files)."""
    try:
        if name == "nuscenes":
            return _stats(Path(dataroot) / version, (".json",))
        return _stats(Path(dataroot), ("calib.txt", "poses.txt", "times.txt"))
    except OSError:
        return ()  # the adapter itself says what is wrong with the folder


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
