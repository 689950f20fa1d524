"""SemanticKITTI predictions, as the semantic-kitti-api's ``evaluate_semantics.py`` reads them.

Layout::

    OUT/sequences/NN/predictions/NNNNNN.label   one uint32 per point of velodyne/NNNNNN.bin, in its
                                                order: the raw SemanticKITTI id of the predicted learning
                                                class through ``learning_map_inv`` (instance bits 0)

A scan's token is ``NN_NNNNNN`` (sequence, scan index), so the file names need no table. With
``--dataroot`` (the folder holding ``sequences/`` or ``dataset/sequences/``), each scan's velodyne file
proves the stored points are its points (`base.check_original_points`); without it the count and order
are the folder's, which the pipeline keeps as the file's.

``LEARNING_MAP_INV`` and ``CLASS_NAMES`` are SemanticKITTI's (``config/semantic-kitti.yaml``, FORMATS.md
section 1); the trainer keeps its own copy (it never imports the pipeline) and a test checks it against the
pipeline's.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.downstream.scans import Scan, ScanRef
from superflow.trainer.errors import TrainerError
from superflow.trainer.predict.base import PredictContext, check_original_points, refuse_options, write_labels

logger = logging.getLogger(__name__)

NAME = "semantickitti"
# Learning class (1..19; 0 = ignore) -> the raw id written back (`learning_map_inv`).
LEARNING_MAP_INV: dict[int, int] = {
    0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40, 10: 44, 11: 48, 12: 49, 13: 50,
    14: 51, 15: 70, 16: 71, 17: 72, 18: 80, 19: 81,
}
CLASS_NAMES: tuple[str, ...] = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist", "motorcyclist", "road",
    "parking", "sidewalk", "other-ground", "building", "fence", "vegetation", "trunk", "terrain", "pole",
    "traffic-sign",
)
_TOKEN = re.compile(r"^(\d{2})_(\d{6})$")
_POINT_COLUMNS = 4  # velodyne .bin: x, y, z, remission


def raw_labels(labels: NDArray[np.integer]) -> NDArray[np.uint32]:
    """Learning classes 0..19 -> raw SemanticKITTI ids (little-endian uint32, as .label files hold them)
    through `LEARNING_MAP_INV`."""
    table = np.zeros(len(LEARNING_MAP_INV), dtype="<u4")
    for learned, raw in LEARNING_MAP_INV.items():
        table[learned] = raw
    return table[np.asarray(labels, dtype=np.int64)]


def scan_file(token: str) -> tuple[str, str]:
    """(sequence, six-digit scan index) of a SemanticKITTI scan token ``NN_NNNNNN``."""
    match = _TOKEN.match(token)
    if match is None:
        raise TrainerError(f"scan token {token!r} is not SemanticKITTI's NN_NNNNNN (sequence_scan); "
                           "was this folder written by `superflow-pipeline scans --dataset semantickitti`?")
    return match.group(1), match.group(2)


def _sequences_root(dataroot: Path) -> Path:
    for candidate in (dataroot, dataroot / "dataset"):
        if (candidate / "sequences").is_dir():
            return candidate / "sequences"
    raise TrainerError(f"--dataroot {dataroot} holds no sequences/ folder (nor dataset/sequences/)")


class SemanticKittiWriter:
    """Writes ``sequences/NN/predictions/NNNNNN.label`` per scan."""

    def __init__(self, context: PredictContext) -> None:
        refuse_options(context, NAME)
        index = context.index
        if not index.dataset.lower().startswith("semantickitti"):
            raise TrainerError(f"{NAME} writes SemanticKITTI predictions; {index.root} holds {index.dataset!r} "
                               "scans (nuScenes: --format nuscenes-lidarseg)")
        if index.class_names != CLASS_NAMES:
            raise TrainerError(f"{NAME} writes the 19 SemanticKITTI classes {list(CLASS_NAMES)}; "
                               f"{index.root} labels {list(index.class_names)}")
        self.out = context.out
        self.sequences = _sequences_root(context.dataroot) if context.dataroot is not None else None

    def write(self, ref: ScanRef, scan: Scan, labels: NDArray[np.int64]) -> Path:
        sequence, number = scan_file(ref.token)
        if self.sequences is not None:
            check_original_points(scan, self.sequences / sequence / "velodyne" / f"{number}.bin", _POINT_COLUMNS)
        if labels.size and (int(labels.min()) < 1 or int(labels.max()) > len(CLASS_NAMES)):
            raise TrainerError(f"scan {ref.token}: predictions must be classes 1..{len(CLASS_NAMES)}")
        return write_labels(self.out / "sequences" / sequence / "predictions" / f"{number}.label", raw_labels(labels))

    def close(self) -> list[Path]:
        return []
