"""The dataset adapter protocol: what the engine needs from a dataset, and the typed arrays it loads.

An adapter turns one dataset on disk into records (`KeyframeRecord`, `superflow.pipeline.base.records`)
and loads their arrays. Nothing else in the pipeline knows a dataset's layout: the stage cores are
pure functions of records and arrays, and the engine's input side (`superflow.pipeline.run.dataset_inputs`) is
the only caller of the loaders. Adding a dataset is one adapter module, one entry in
`superflow.pipeline.datasets.catalog.ADAPTERS`, and its tests (docs/ADDING_A_DATASET.md).

A dataset whose cameras also come with annotation maps (a class and an object id per pixel) says so
by being a `CameraTruthAdapter` too: the `synthetic_gt` superpixel backend reads those maps. A dataset
with cameras names them in shard order (`CameraAdapter.camera_channels`). A dataset whose labels cover
only some samples (Waymo: about one frame in five) says which (`LabelledSubsetAdapter.has_labels`): the
scans layout, for downstream training and evaluation, takes only those and counts the others as skipped.

Loaders raise the project's `DatasetError` family (naming the file and what to do); the engine then
quarantines the one sample that needed it.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from superflow.pipeline.base.records import CameraFrame, CameraTruth, KeyframeRecord, LidarScan, SceneRecord, SweepFrame


class DatasetAdapter(Protocol):
    """One dataset on disk, seen as scenes of samples. See the module docstring."""

    @property
    def name(self) -> str:
        """What outputs store as their dataset, e.g. "nuscenes/v1.0-trainval", "semantickitti"."""
        ...

    @property
    def class_names(self) -> tuple[str, ...]:
        """Name of learning class i + 1 (label 0 is ignore)."""
        ...

    @property
    def has_cameras(self) -> bool:
        """Whether records carry cameras (training shards need them; scans do not)."""
        ...

    @property
    def has_poses(self) -> bool:
        """Whether `KeyframeRecord.global_from_lidar` is a real pose of each scan in one frame per scene
        (temporal voting and sweeps need it); False: the dataset has none (or none usable) and the
        records carry the identity, which nothing may treat as a pose."""
        ...

    def scenes(self) -> tuple[SceneRecord, ...]:
        """Every selected scene, sorted by name, each with its samples in time order."""
        ...

    def record(self, token: str) -> KeyframeRecord:
        """The record of one sample; no array is loaded."""
        ...

    def scan(self, record: KeyframeRecord) -> LidarScan:
        """The sample's LiDAR sweep and labels."""
        ...

    def sweep(self, sweep: SweepFrame) -> np.ndarray:
        """(Ns, 5) float32 (x, y, z, intensity, ring) of a previous sweep, in its own LiDAR frame."""
        ...

    def image(self, camera: CameraFrame) -> np.ndarray:
        """(H, W, 3) uint8 RGB of one camera image."""
        ...

    def input_stamp(self, token: str) -> Any:
        """A JSON-able description of everything `record(token)` and the loaders read for the sample
        (table rows, file sizes and mtimes); it must change whenever one of them does."""
        ...

    def dataset_stamp(self) -> Any:
        """A JSON-able description of dataset-wide inputs (a category table, a label map)."""
        ...


class CameraTruthAdapter(DatasetAdapter, Protocol):
    """An adapter whose camera images come with annotation maps (what `superpixels.backend=synthetic_gt`
    reads); its `input_stamp` covers the maps' files too."""

    def camera_truth(self, camera: CameraFrame) -> CameraTruth:
        """The camera image's maps: class (H, W) int16 learning class, instance (H, W) int32 object id."""
        ...


class CameraAdapter(DatasetAdapter, Protocol):
    """An adapter with cameras (`has_cameras`): their channels, in the order training shards store them
    (the default of `dataset.cameras`; every record carries a `CameraFrame` of each)."""

    @property
    def camera_channels(self) -> tuple[str, ...]: ...


class LabelledSubsetAdapter(DatasetAdapter, Protocol):
    """An adapter whose labels cover only some samples, and says which."""

    def has_labels(self, token: str) -> bool:
        """Whether sample `token` has point labels (the others' scans carry label 0 everywhere)."""
        ...

