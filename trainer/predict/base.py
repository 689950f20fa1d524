"""What every prediction format shares: the context a writer opens with, the writer protocol, and the
check that a stored scan is its dataset file's point cloud, point for point.

A benchmark reads one label per point of the dataset's own file, in the file's order. The scans and
shard folders keep each keyframe's points exactly as the dataset file holds them (same count, same
order, the sensor's own frame: `superflow.schemas.scans`), and `check_original_points` proves it for
every scan written when the dataset root is at hand: the stored xyz must equal the file's, value for
value. A folder that does not (another dataroot, or a future pipeline that drops or reorders points)
is refused, never written with a misaligned label.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.atomic import atomic_path
from superflow.trainer.downstream.scans import Scan, ScanIndex, ScanRef
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

_NAME = re.compile(r"^[A-Za-z0-9_]+$")


@dataclass(frozen=True)
class PredictContext:
    """What a format's writer is opened with.

    Attributes:
        out: the results folder (empty or new).
        index: the scans being predicted come from this folder.
        dataroot: the dataset's own root folder (None when not given).
        split: the split the results are for (nuScenes' ``lidarseg/<split>/``; None when not given).
        meta: ``submission.json`` meta values given on the command line (nuScenes only).
    """

    out: Path
    index: ScanIndex
    dataroot: Path | None = None
    split: str | None = None
    meta: Mapping[str, bool] = field(default_factory=dict)


class ScanWriter(Protocol):
    """Writes one scan's predictions at a time, then whatever the format adds at the end."""

    def write(self, ref: ScanRef, scan: Scan, labels: NDArray[np.int64]) -> Path:
        """Write ``labels`` (the learning class 1..C of every point of ``scan``); returns the file written."""
        ...

    def close(self) -> list[Path]:
        """Finish the results folder (e.g. nuScenes' submission.json); returns the files written."""
        ...


def check_name(value: str, what: str) -> str:
    """``value`` when it is a plain name (letters, digits, underscores), else a TrainerError."""
    if not _NAME.match(value):
        raise TrainerError(f"{what} {value!r} must be a plain name (letters, digits, underscores), e.g. val")
    return value


def refuse_options(context: PredictContext, format_name: str, *, split: bool = True, meta: bool = True) -> None:
    """Refuse options the format has no use for (a silently ignored option misleads)."""
    if split and context.split is not None:
        raise TrainerError(f"--split names nuScenes' lidarseg/<split>/ folder; {format_name} has none, drop it")
    if meta and context.meta:
        raise TrainerError(f"--meta fills nuScenes' submission.json; {format_name} has none, drop it")


def check_original_points(scan: Scan, path: Path, columns: int) -> None:
    """Refuse a stored scan that is not the dataset file's cloud: same count, same xyz in the same order.

    Args:
        scan: the scan as the folder stores it.
        path: the dataset's point file (float32 rows of ``columns`` values, x y z first).
        columns: values per point (nuScenes .pcd.bin 5, SemanticKITTI .bin 4).
    """
    if not path.is_file():
        raise TrainerError(f"{path}: no such point file for scan {scan.token}; pass the --dataroot the folder "
                           "was written from")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % columns:
        raise TrainerError(f"{path}: {raw.size * 4} bytes is not a whole number of {columns}-float points; it is corrupt")
    points = raw.reshape(-1, columns)
    if points.shape[0] != scan.xyz.shape[0]:
        raise TrainerError(
            f"scan {scan.token}: the folder stores {scan.xyz.shape[0]} points, {path} holds {points.shape[0]}; "
            "a benchmark needs one label per point of the file, so this folder cannot be written in its format "
            "(was it written from another --dataroot, or did the pipeline drop points?)"
        )
    if not np.array_equal(points[:, :3], scan.xyz):
        raise TrainerError(
            f"scan {scan.token}: the stored points are not {path}'s in its order; a benchmark reads labels in the "
            "file's point order, so this folder cannot be written in its format (another --dataroot?)"
        )


def write_labels(path: Path, labels: NDArray[np.generic]) -> Path:
    """Write ``labels`` as raw bytes (the array's own dtype, no header), atomically."""
    with atomic_path(path) as tmp:
        np.ascontiguousarray(labels).tofile(tmp)
    return path
