"""External inputs of the stage graph: the dataset's records of a work unit, loaded on the worker.

The loader objects are small and picklable (they travel to dask workers); each worker process builds
its adapter once and keeps it, since reading the tables of the full nuScenes takes seconds.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from superflow.pipeline.dag import WorkUnit
from superflow.pipeline.datasets.nuscenes import NuScenesReader
from superflow.pipeline.records import KeyframeRecord
from superflow.pipeline.settings import DatasetConfig
from superflow.schemas.errors import ConfigError, SuperFlowError

KNOWN_DATASETS = ("nuscenes",)


@functools.lru_cache(maxsize=4)
def open_reader(name: str, dataroot: str, version: str, num_sweeps: int) -> NuScenesReader:
    """The dataset adapter for `name` (cached per process)."""
    if name == "nuscenes":
        return NuScenesReader(dataroot, version, n_sweeps=num_sweeps)
    raise ConfigError(f"unknown dataset {name!r}; known datasets: {list(KNOWN_DATASETS)}")


@dataclass(frozen=True)
class UnitRecords:
    """A unit's keyframe records, the samples whose records could not be read, and the adapter."""

    records: dict[str, KeyframeRecord]
    errors: dict[str, str]
    reader: NuScenesReader


@dataclass(frozen=True)
class DatasetSource:
    """Loads a unit's keyframe records on the worker: `load(unit) -> UnitRecords`."""

    dataset: DatasetConfig
    num_sweeps: int

    def reader(self) -> NuScenesReader:
        return open_reader(self.dataset.name, self.dataset.dataroot, self.dataset.version, self.num_sweeps)

    def load(self, unit: WorkUnit) -> UnitRecords:
        reader = self.reader()
        records: dict[str, KeyframeRecord] = {}
        errors: dict[str, str] = {}
        for token in unit.samples:
            try:
                records[token] = reader.keyframe(token)
            except SuperFlowError as err:  # one bad record quarantines its sample, not the unit
                errors[token] = str(err)
        return UnitRecords(records=records, errors=errors, reader=reader)

    def salt(self) -> str:
        return f"{self.dataset.name}:{self.dataset.version}:{self.num_sweeps}"


@dataclass(frozen=True)
class ShardPaths:
    """Where each unit's shard goes: `load(unit) -> (output root, "shards/shard-00003.zarr")`.

    Shards are numbered by unit order over the whole dataset, so `--limit` keeps the names stable.
    The fingerprint covers the relative path only: moving the output folder invalidates nothing.
    """

    root: str
    paths: tuple[tuple[str, str], ...]  # (unit_id, relative path)

    def load(self, unit: WorkUnit) -> tuple[str, str]:
        return self.root, dict(self.paths)[unit.unit_id]

    def fingerprint(self, unit: WorkUnit) -> str:
        return dict(self.paths)[unit.unit_id]
