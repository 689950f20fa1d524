"""Which adapters exist, and opening one: the one place that names the production datasets.

An adapter is one `AdapterEntry` of `ADAPTERS`: its `dataset.name`, what it reads, the index files its
constructor reads, and the function that opens it (a few lines here, which import the adapter's
module only when it is opened). A caller that knows more datasets passes its own list, e.g.
`superflow-pipeline` adds the synthetic world's entry (`superflow.synth.datasets.SYNTHETIC`).

An adapter is opened once per process and kept while its index files are unchanged (reading the
tables of the full nuScenes takes seconds); the cache key holds the (size, mtime_ns) of those files,
so a long-lived worker (a dask distributed cluster, a test session) never serves tables that have
since been repaired.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.schemas.errors import ConfigError

# open(dataroot, version, num_sweeps, scenes, split) -> the adapter; ConfigError for a setting the
# dataset does not have.
Opener = Callable[[str, str, int, tuple[str, ...], str], DatasetAdapter]


@dataclass(frozen=True)
class AdapterEntry:
    """One adapter: its `dataset.name`, what it reads, the index files its constructor reads (globs under
    the dataroot, `{version}` standing for `dataset.version`: when one of them changes, a cached adapter
    is opened again) and the module-level function that opens it."""

    name: str
    description: str
    index_files: tuple[str, ...]
    open: Opener


def _open_nuscenes(dataroot: str, version: str, num_sweeps: int, scenes: tuple[str, ...], split: str) -> DatasetAdapter:
    from superflow.pipeline.datasets.nuscenes.adapter import NuScenesAdapter

    if split:
        raise ConfigError(f"dataset.split={split!r}: nuScenes splits are scene lists; give them as "
                          "dataset.scenes=[...] (docs/CONFIG.md) and leave dataset.split empty")
    return NuScenesAdapter(dataroot, version, num_sweeps=num_sweeps, scenes=scenes)


def _open_semantickitti(dataroot: str, version: str, num_sweeps: int, scenes: tuple[str, ...], split: str) -> DatasetAdapter:
    from superflow.pipeline.datasets.semantickitti.adapter import SemanticKittiAdapter

    return SemanticKittiAdapter(dataroot, split=split, scenes=scenes)


ADAPTERS: tuple[AdapterEntry, ...] = (
    AdapterEntry("nuscenes", "nuScenes v1.0 tables + lidarseg (the synthetic world is written in this format too)",
                 ("{version}/*.json",), _open_nuscenes),
    AdapterEntry("semantickitti", "SemanticKITTI sequences (velodyne, labels, calib, poses, times); camera-free",
                 ("sequences/*/calib.txt", "sequences/*/poses.txt", "sequences/*/times.txt",
                  "dataset/sequences/*/calib.txt", "dataset/sequences/*/poses.txt", "dataset/sequences/*/times.txt"),
                 _open_semantickitti),
)


def adapter_names(adapters: Sequence[AdapterEntry] = ADAPTERS) -> tuple[str, ...]:
    """The `dataset.name`s of `adapters`, in order (what `--dataset` accepts)."""
    return tuple(entry.name for entry in adapters)


def adapter_entry(name: str, adapters: Sequence[AdapterEntry] = ADAPTERS) -> AdapterEntry:
    """The entry called `name`; ConfigError listing the known names otherwise."""
    for entry in adapters:
        if entry.name == name:
            return entry
    raise ConfigError(f"unknown dataset {name!r}; known datasets: {', '.join(adapter_names(adapters))}")


def index_signature(entry: AdapterEntry, dataroot: str, version: str) -> tuple[tuple[str, int, int], ...]:
    """(file, size, mtime_ns) of the index files of `entry` under `dataroot`."""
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


def open_adapter(entry: AdapterEntry, dataroot: str, version: str, *, num_sweeps: int = 0,
                 scenes: tuple[str, ...] = (), split: str = "") -> DatasetAdapter:
    """The adapter of `entry` over `dataroot` (cached per process while its index files are unchanged).

    Raises:
        ConfigError: a setting the dataset does not have.
        DatasetError: the folder is not such a dataset (the adapter's message names what is missing).
    """
    return _open(entry, dataroot, version, num_sweeps, scenes, split, index_signature(entry, dataroot, version))


@functools.lru_cache(maxsize=4)
def _open(entry: AdapterEntry, dataroot: str, version: str, num_sweeps: int, scenes: tuple[str, ...], split: str,
          signature: Any) -> DatasetAdapter:
    return entry.open(dataroot, version, num_sweeps, scenes, split)
