"""The engine's input side: every dataset read of a run goes through here, and only here.

The graph's dataset inputs (the layouts' `RunInput`s of source "dataset", `superflow.pipeline.run.graph`)
are read from the dataset's adapter on the worker, per sample when a stage asks for that sample:

    record        the sample's `KeyframeRecord` (tables only)              calibrate, neighbours, write
    scan          its LiDAR points and labels (`LidarScan`)                project, sweeps, write; points
    sweeps        its K previous sweeps, with their motion compensation    sweeps
    images        its camera images, decoded once (and annotation maps    superpixels (which also runs the
                  where the superpixel backend reads them)                 teacher, so nothing decodes twice)
    dataset_info  the dataset's name and classes, once per unit            write

A loader's DatasetError quarantines that sample for that stage, with the adapter's message.

Input fingerprints: all four share the unit's fingerprint, which digests, for every sample of the unit,
the adapter's `input_stamp` (nuScenes: the table rows its record is built from and the size and
mtime_ns of every data file those rows name), the dataset-wide stamp (the category table) and the
settings the loaders use. Repairing a file or a row changes the fingerprints of exactly the units that
read it. Content digests would survive a `touch` but cost a full read of the dataset per run; size +
mtime_ns costs one stat per file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from superflow.pipeline.dag import ExternalInput, WorkUnit
from superflow.pipeline.dag.fingerprint import digest
from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.pipeline.datasets.catalog import AdapterEntry, open_adapter
from superflow.pipeline.base.errors import DataFileError, MissingRecordError, StageError
from superflow.pipeline.base.records import (
    CameraFrame,
    CameraImages,
    CameraTruth,
    DatasetInfo,
    KeyframeRecord,
    LidarScan,
    SweepCloud,
)
from superflow.pipeline.run.settings import DatasetConfig

def camera_truth_of(adapter: DatasetAdapter) -> Callable[[CameraFrame], CameraTruth]:
    """The adapter's `camera_truth` (`CameraTruthAdapter`); DataFileError where its dataset has no maps."""
    loader = getattr(adapter, "camera_truth", None)
    if loader is None:
        raise DataFileError(f"dataset {adapter.name!r} has no per-camera annotation maps, which "
                            "superpixels.backend=synthetic_gt reads; choose another backend, or a dataset whose "
                            "adapter reads them (the synthetic world's: --dataset synthetic)")
    return loader


@dataclass(frozen=True)
class DatasetInputs:
    """Reads one dataset for a run: picklable (it travels to the workers, which open the adapter once).

    `entry`: the catalog entry of `dataset.name` (`superflow.pipeline.datasets.catalog`); `truth`:
    whether `images` also reads each camera's annotation maps (the synthetic_gt backend).
    """

    dataset: DatasetConfig
    num_sweeps: int
    entry: AdapterEntry
    truth: bool = False
    known: tuple[AdapterEntry, ...] = ()  # the other datasets: a dataroot of another layout is named as such
    _fingerprints: dict[str, str] = field(default_factory=dict, compare=False, hash=False, repr=False)
    _opened: dict[str, DatasetAdapter] = field(default_factory=dict, compare=False, hash=False, repr=False)

    def adapter(self) -> DatasetAdapter:
        """The adapter, opened once per copy of this object: once per task on a worker (each task
        unpickles its own copy), so its index files are checked per task, not per sample and loader."""
        if "adapter" not in self._opened:
            d = self.dataset
            self._opened["adapter"] = open_adapter(self.entry, d.dataroot, d.version, num_sweeps=self.num_sweeps,
                                                   scenes=d.scenes, split=d.split, label_config=d.label_config,
                                                   adapters=self.known, waymo=d.waymo)
        return self._opened["adapter"]

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_opened"] = {}  # the adapter (a dataset's tables) never travels: the worker opens its own
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)

    def record(self, unit: WorkUnit, token: str) -> KeyframeRecord:
        return self.adapter().record(token)

    def scan(self, unit: WorkUnit, token: str) -> LidarScan:
        adapter = self.adapter()
        return adapter.scan(adapter.record(token))

    def sweeps(self, unit: WorkUnit, token: str) -> tuple[SweepCloud, ...]:
        adapter = self.adapter()
        record = adapter.record(token)
        clouds = [(adapter.sweep(s), s) for s in record.sweeps[: self.num_sweeps]]
        return tuple(SweepCloud(c[:, :3], c[:, 3], s.lidar_from_sweep, s.time_lag_s) for c, s in clouds)

    def images(self, unit: WorkUnit, token: str) -> CameraImages:
        adapter = self.adapter()
        by_channel = {c.channel: c for c in adapter.record(token).cameras}
        missing = [c for c in self.dataset.cameras if c not in by_channel]
        if missing:
            raise MissingRecordError(f"sample {token} has no camera {missing}; it has {sorted(by_channel)}")
        cameras = [by_channel[c] for c in self.dataset.cameras]
        truth = tuple(camera_truth_of(adapter)(c) for c in cameras) if self.truth else None
        return CameraImages(rgb=tuple(adapter.image(c) for c in cameras), truth=truth)

    def camera_image(self, token: str, channel: str) -> np.ndarray:
        """One camera image of a sample (what the dataset-level clusters fit reads)."""
        adapter = self.adapter()
        for camera in adapter.record(token).cameras:
            if camera.channel == channel:
                return adapter.image(camera)
        raise MissingRecordError(f"sample {token} has no camera {channel!r}")

    def fingerprint(self, unit: WorkUnit) -> str:
        """The unit's input fingerprint (see the module docstring); computed once per run and unit."""
        if unit.unit_id not in self._fingerprints:
            adapter = self.adapter()
            samples = [{"token": t, "inputs": digest(adapter.input_stamp(t))} for t in unit.samples]
            self._fingerprints[unit.unit_id] = digest({
                "salt": self.salt(), "dataset": digest(adapter.dataset_stamp()), "unit": unit.unit_id, "samples": samples,
            })
        return self._fingerprints[unit.unit_id]

    def dataset_info(self, unit: WorkUnit) -> DatasetInfo:
        """The dataset's name, learning classes and whether it has poses (what a group records of its dataset)."""
        adapter = self.adapter()
        return DatasetInfo(adapter.name, adapter.class_names, bool(adapter.has_poses))

    def info_fingerprint(self, unit: WorkUnit) -> str:
        return digest({"salt": self.salt(), "dataset": digest(self.adapter().dataset_stamp())})

    def salt(self) -> str:
        return f"{self.dataset.name}:{self.dataset.version}:{self.dataset.split}:{self.num_sweeps}:{self.truth}"

    def external(self, name: str, *, per_sample: bool) -> ExternalInput:
        """The graph input `name` (a layout's `RunInput` from this source): read by the method of that
        name; the per-sample ones share the unit's fingerprint, `dataset_info` has its own (the dataset
        stamp: it does not change when one sample's file does)."""
        loaders = {"record": self.record, "scan": self.scan, "sweeps": self.sweeps, "images": self.images,
                   "dataset_info": self.dataset_info}
        if name not in loaders:
            raise StageError(f"the dataset input side reads no {name!r}; it reads {', '.join(loaders)}")
        if per_sample:
            return ExternalInput(load=loaders[name], fingerprint=self.fingerprint, per_sample=True)
        return ExternalInput(load=loaders[name], fingerprint=self.info_fingerprint)
