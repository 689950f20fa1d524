"""External inputs of the stage graph: the dataset's records of a work unit, loaded on the worker.

The loader objects are small and picklable (they travel to dask workers); each worker process builds
its adapter once and keeps it, since reading the tables of the full nuScenes takes seconds. The cache
is keyed by the size and mtime of every table file too, so a long-lived worker (a dask distributed
cluster, a test session) never serves tables that have since been repaired.

Input fingerprints: `DatasetSource.fingerprint(unit)` digests, for every sample of the unit, the table
rows its record is built from (sample, scene, neighbouring samples, every keyframe sample_data of the
sample and the LiDAR's previous sweeps, their ego poses and calibrated sensors, the lidarseg row) and
the size and mtime_ns of every data file those rows name (points, sweeps, images, labels, and the
synthetic world's ground-truth maps where the dataroot has them), plus the category table. Repairing a
file or a row changes the fingerprints of exactly the units that read it. Content digests would survive
a `touch` but cost a full read of the dataset per run; size + mtime_ns costs one stat per file.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.dag import WorkUnit
from superflow.pipeline.dag.fingerprint import digest
from superflow.pipeline.datasets.nuscenes import NuScenesReader
from superflow.pipeline.datasets.nuscenes.inputs import file_stat
from superflow.pipeline.records import KeyframeRecord
from superflow.pipeline.settings import DatasetConfig
from superflow.pipeline.superpixels.onnx_sidecar import sidecar_path
from superflow.pipeline.synth.ground_truth import camera_gt_paths, gt_root
from superflow.schemas.errors import ConfigError, SuperFlowError

KNOWN_DATASETS = ("nuscenes",)


def _tables_signature(dataroot: str, version: str) -> tuple[tuple[str, int, int], ...]:
    """(name, size, mtime_ns) of every table file: a changed table means a fresh reader."""
    folder = Path(dataroot) / version
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError:
        return ()  # the reader itself says what is wrong with the folder
    out = []
    for entry in entries:
        if entry.name.endswith(".json"):
            st = entry.stat()
            out.append((entry.name, int(st.st_size), int(st.st_mtime_ns)))
    return tuple(out)


def open_reader(name: str, dataroot: str, version: str, num_sweeps: int) -> NuScenesReader:
    """The dataset adapter for `name` (cached per process while its tables are unchanged)."""
    return _open_reader(name, dataroot, version, num_sweeps, _tables_signature(dataroot, version))


@functools.lru_cache(maxsize=4)
def _open_reader(name: str, dataroot: str, version: str, num_sweeps: int, signature: Any) -> NuScenesReader:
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

    def fingerprint(self, unit: WorkUnit) -> str:
        """The unit's input fingerprint: its samples' table rows and the stats of their files."""
        reader = self.reader()
        root = reader.dataroot
        gt = gt_root(root, reader.version).is_dir()
        samples = []
        for token in unit.samples:
            inputs = reader.inputs(token)
            stats = inputs.stats(root)
            if gt:  # the synthetic world's per-camera ground truth, read by the synthetic_gt backend
                for key, row in inputs.rows.items():
                    if key.startswith("sample_data/") and row is not None and row.get("fileformat") != "pcd":
                        stats.extend(file_stat(p, root) for p in camera_gt_paths(root, reader.version, row["token"]))
            samples.append({"token": token, "rows": digest(inputs.rows), "files": stats})
        return digest({"salt": self.salt(), "categories": digest(reader.categories), "unit": unit.unit_id,
                       "samples": samples})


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


@dataclass(frozen=True)
class ModelFiles:
    """Model files a stage reads through its config (an ONNX superpixel model, its sidecar and text
    embeddings; a teacher checkpoint). `load` gives nothing: the stage opens them itself. The
    fingerprint is each file's size and mtime_ns, so re-exporting a model to the same path re-runs the
    stages that use it, as a repaired data file does; the path itself is in the stage's config slice.
    """

    paths: tuple[str, ...]

    def load(self, unit: WorkUnit) -> None:
        return None

    def fingerprint(self, unit: WorkUnit) -> str:
        stats = []
        for path in self.paths:
            try:
                st = os.stat(path)
                stats.append((path, int(st.st_size), int(st.st_mtime_ns)))
            except OSError:
                stats.append((path, None, None))
        return digest(stats)


def superpixel_model_files(config: Any) -> ModelFiles:
    """The files the `onnx` superpixel backend reads: model, sidecar (when present) and text embeddings."""
    onnx = config.superpixels.onnx
    if config.superpixels.backend != "onnx" or onnx is None:
        return ModelFiles(())
    paths = [str(onnx.model_path), str(sidecar_path(onnx.model_path))]
    if onnx.text_embeddings:
        paths.append(str(onnx.text_embeddings))
    return ModelFiles(tuple(paths))


def teacher_files(config: Any) -> ModelFiles:
    """The teacher's weights file (DINOv2/ResNet checkpoint or ONNX teacher), when it has one."""
    checkpoint = config.features.teacher.checkpoint
    return ModelFiles((str(checkpoint),) if checkpoint else ())
