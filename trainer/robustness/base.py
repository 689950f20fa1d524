"""What every corruption shares: the (N, 5) point layout, the result type and the label rules.

Points are (N, 5) float32: x, y, z (metres, the scan's LiDAR frame), intensity on nuScenes' 0..255
scale (`INTENSITY_FULL_SCALE`; the evaluation adapter rescales other datasets, e.g. SemanticKITTI's
0..1 remission, before and after), ring (laser index 0..R-1, stored as a float). Labels are the
project's learning ids: 1..C, 0 = ignore.

Label rules (Robo3D): a point a corruption moves or adds gets the ignore label (Robo3D writes 41 fog,
42 snow, 43 crosstalk, ids outside the learning map); a point it removes takes its label with it. The
result also says where every output row came from (``source``), so a test or a caller can follow the
labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.errors import TrainerError

IGNORE = 0
INTENSITY_FULL_SCALE = 255.0
# The version of what the corruptions compute: bumped whenever any corruption gives other points for the
# same scan and seed, so a robustness.json scored with older physics is never reused as a CE reference
# (2: fog, wet ground and snow as Robo3D computes them).
CORRUPTIONS_VERSION = 2
X, Y, Z, INTENSITY, RING = range(5)
NUM_COLUMNS = 5


class CorruptionError(TrainerError):
    """A corruption cannot run: bad points, an unknown corruption or severity, an unreadable table."""


@dataclass(frozen=True)
class ScanContext:
    """What a corruption needs to know about the dataset beyond the points.

    Attributes:
        num_rings: the sensor's beam count (32 nuScenes, 64 SemanticKITTI).
        ground_ids: learning ids of the ground classes wet ground and snow fit on (road, sidewalk...).
        echo_ids: learning ids of the vehicle classes incomplete echo thins out.
        min_ground_points: wet ground leaves a scan with fewer ground points unchanged (Robo3D: 1000).
    """

    num_rings: int
    ground_ids: tuple[int, ...]
    echo_ids: tuple[int, ...]
    min_ground_points: int = 1000


@dataclass(frozen=True, eq=False)
class Corrupted:
    """One corrupted scan.

    Attributes:
        points: (M, 5) float32, the layout of the input.
        labels: (M,) uint8; moved or added points hold IGNORE.
        source: (M,) int64, the input row each output row came from.
        moved: (M,) bool, rows whose position the corruption changed (their label is IGNORE).
    """

    points: NDArray[np.float32]
    labels: NDArray[np.uint8]
    source: NDArray[np.int64]
    moved: NDArray[np.bool_]

    @property
    def num_points(self) -> int:
        """M."""
        return int(self.labels.shape[0])


def check_points(points: NDArray[np.floating], labels: NDArray[np.integer]) -> None:
    """Raise CorruptionError unless points is (N, 5) and labels (N,)."""
    if points.ndim != 2 or points.shape[1] != NUM_COLUMNS:
        raise CorruptionError(f"points must be (N, {NUM_COLUMNS}) x, y, z, intensity, ring; got {points.shape}")
    if labels.shape != (points.shape[0],):
        raise CorruptionError(f"labels must be ({points.shape[0]},) to match the points; got {labels.shape}")


def kept(points: NDArray[np.floating], labels: NDArray[np.integer], keep: NDArray[np.bool_] | NDArray[np.int64]) -> Corrupted:
    """The rows ``keep`` (a mask or indices) of the scan, unmoved: removed points take their labels along."""
    index = np.flatnonzero(keep) if keep.dtype == np.bool_ else np.asarray(keep, dtype=np.int64)
    return Corrupted(points=np.ascontiguousarray(points[index], dtype=np.float32),
                     labels=np.asarray(labels[index], dtype=np.uint8), source=index,
                     moved=np.zeros(index.size, dtype=bool))


def unchanged_rows(points: NDArray[np.floating], labels: NDArray[np.integer], new_points: NDArray[np.floating],
                   moved: NDArray[np.bool_]) -> Corrupted:
    """Every input row, with ``new_points``; the ``moved`` rows lose their labels (IGNORE)."""
    new_labels = np.asarray(labels, dtype=np.uint8).copy()
    new_labels[moved] = IGNORE
    return Corrupted(points=np.ascontiguousarray(new_points, dtype=np.float32), labels=new_labels,
                     source=np.arange(points.shape[0], dtype=np.int64), moved=np.asarray(moved, dtype=bool))


def ranges(points: NDArray[np.floating]) -> NDArray[np.float64]:
    """(N,) float64 distance of each point from the sensor."""
    return np.linalg.norm(points[:, :3].astype(np.float64), axis=1)


def ground_mask(labels: NDArray[np.integer], context: ScanContext) -> NDArray[np.bool_]:
    """(N,) bool: points of a ground class."""
    return np.isin(labels, np.asarray(context.ground_ids, dtype=np.int64))
