"""Where a Waymo v2 download keeps its segments, and which frames each has (the adapter's index).

Two layouts are read (docs/datasets/waymo.md):

    DATAROOT/<tag>/<segment>.parquet                     one split, as the tutorial lays it out
    DATAROOT/{training,validation,testing}/<tag>/...     the bucket's split folders above that

A segment is a `vehicle_pose` file: its rows (segment, timestamp) are the frames, in time order; its
labelled frames are the TOP rows of its `lidar_segmentation` file (none when the segment has no such
file: the testing split, or a download without labels). Only those two components' key columns are
read here; everything else is read per frame (`reader.py`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.datasets.waymo.columns import (
    CAMERA_COMPONENTS,
    LASER,
    LIDAR_SEGMENTATION,
    TIMESTAMP,
    TOP,
    VEHICLE_POSE,
    Component,
)
from superflow.pipeline.datasets.waymo.parquet import ComponentFile
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

SPLITS = ("training", "validation", "testing")
PARQUET = ".parquet"


@dataclass(frozen=True)
class Segment:
    """One segment: its name, the split folder holding its components, its frames and labelled frames.

    Attributes:
        name: the segment context name (the file stem).
        split: its split folder's name ("" when the dataroot is one split itself).
        folder: the folder holding `<tag>/<name>.parquet`.
        timestamps: (T,) int64 frame timestamps (microseconds), increasing.
        labelled: the timestamps with TOP labels.
    """

    name: str
    split: str
    folder: Path
    timestamps: np.ndarray
    labelled: frozenset[int]

    def path(self, component: Component) -> Path:
        return self.folder / component.tag / f"{self.name}{PARQUET}"


def split_folders(root: Path, split: str) -> dict[str, Path]:
    """The split folders to read: {split name: folder}, "" for a dataroot that is one split.

    Raises:
        MissingTableError: `root` holds no Waymo v2 components (naming the folders expected).
        ConfigError: `split` is not a split the folder has.
    """
    if (root / VEHICLE_POSE.tag).is_dir():
        if split and split != root.name:
            raise ConfigError(f"dataset.split={split!r}: {root} is one split already (it holds the component "
                              f"folders); point dataset.dataroot at the folder above it, or leave dataset.split empty")
        return {"": root}
    found = {s: root / s for s in SPLITS if (root / s / VEHICLE_POSE.tag).is_dir()}
    if not found:
        raise MissingTableError(
            f"{root} is not a Waymo Open Dataset v2 folder: expected the component folders "
            f"({root}/{VEHICLE_POSE.tag}/<segment>.parquet, {root}/lidar/..., ...) or the bucket's split folders "
            f"({root}/training/{VEHICLE_POSE.tag}/<segment>.parquet, {root}/validation/...)")
    if not split:
        return found
    if split not in SPLITS:
        raise ConfigError(f"dataset.split={split!r} is not a Waymo split; use one of {', '.join(SPLITS)}")
    if split not in found:
        raise ConfigError(f"dataset.split={split!r}: {root} has no {split}/ folder (it has {', '.join(found)})")
    return {split: found[split]}


def read_segment(name: str, split: str, folder: Path) -> Segment:
    """A segment's frames and labelled frames, from the key columns of two components.

    Raises:
        MissingTableError: the vehicle_pose file is unreadable or its timestamps repeat.
    """
    poses = ComponentFile(folder / VEHICLE_POSE.tag / f"{name}{PARQUET}", VEHICLE_POSE, name)
    try:
        times = poses.index().keys[:, poses.index().names.index(TIMESTAMP)]
    except DataFileError as e:
        raise MissingTableError(str(e)) from e
    ordered = np.sort(times)
    if ordered.size == 0 or np.any(np.diff(ordered) <= 0):
        raise MissingTableError(f"{poses.path}: the frame timestamps are empty or repeat; re-download this file")
    labels = ComponentFile(folder / LIDAR_SEGMENTATION.tag / f"{name}{PARQUET}", LIDAR_SEGMENTATION, name)
    labelled: frozenset[int] = frozenset()
    if labels.path.is_file():
        try:
            index = labels.index()
        except DataFileError as e:
            raise MissingTableError(str(e)) from e
        top = index.keys[:, index.names.index(LASER)] == TOP
        labelled = frozenset(int(t) for t in index.keys[top, index.names.index(TIMESTAMP)])
    return Segment(name, split, folder, ordered, labelled)


def find_segments(root: Path, split: str, wanted: tuple[str, ...] = ()) -> tuple[Segment, ...]:
    """Every segment of the selected splits (only `wanted` ones, if given), sorted by name.

    Raises:
        ConfigError: a wanted segment is not there, or a segment name is in two splits.
    """
    segments: dict[str, Segment] = {}
    for split_name, folder in split_folders(root, split).items():
        for path in sorted((folder / VEHICLE_POSE.tag).glob(f"*{PARQUET}")):
            if wanted and path.stem not in wanted:
                continue
            if path.stem in segments:
                raise ConfigError(f"segment {path.stem} is in two splits ({segments[path.stem].folder} and {folder}); "
                                  "choose one with dataset.split")
            segments[path.stem] = read_segment(path.stem, split_name, folder)
    unknown = sorted(set(wanted) - set(segments))
    if unknown:
        raise ConfigError(f"dataset.scenes names segments {unknown[:5]} that {root} does not have "
                          f"(first known: {sorted(segments)[:3]})")
    logger.info("waymo %s: %d segments, %d frames, %d labelled", root, len(segments),
                sum(s.timestamps.size for s in segments.values()), sum(len(s.labelled) for s in segments.values()))
    return tuple(segments[name] for name in sorted(segments))


def has_cameras(root: Path, split: str) -> bool:
    """Whether every selected split folder has the camera components' folders."""
    return all(all((folder / c.tag).is_dir() for c in CAMERA_COMPONENTS) for folder in split_folders(root, split).values())
