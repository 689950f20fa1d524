"""The benchmark formats `superflow-train predict` writes: one explicit list, one entry per format.

To add a dataset's format when its adapter lands: write its `ScanWriter` (a module beside
``nuscenes.py``: how a scan token names its file, the label encoding, what the folder needs at the end,
and a check of the stored points against the dataset's file) and add one `PredictionFormat` here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from superflow.trainer.errors import TrainerError
from superflow.trainer.predict import nuscenes, semantickitti
from superflow.trainer.predict.base import PredictContext, ScanWriter


@dataclass(frozen=True)
class PredictionFormat:
    """One benchmark's prediction layout.

    Attributes:
        name: the ``--format`` value.
        reads: the official tool that reads the folder, for messages and docs.
        layout: where the files go, in one line.
        open: a writer for a results folder (it refuses data, classes or options the format cannot take).
    """

    name: str
    reads: str
    layout: str
    open: Callable[[PredictContext], ScanWriter]


FORMATS: tuple[PredictionFormat, ...] = (
    PredictionFormat(
        nuscenes.NAME, "nuscenes-devkit lidarseg (LidarSegEval, validate_submission)",
        "lidarseg/<split>/<lidar_sample_data_token>_lidarseg.bin (uint8 1..16) + <split>/submission.json",
        nuscenes.NuScenesLidarsegWriter,
    ),
    PredictionFormat(
        semantickitti.NAME, "semantic-kitti-api evaluate_semantics.py",
        "sequences/NN/predictions/NNNNNN.label (uint32 raw ids through learning_map_inv)",
        semantickitti.SemanticKittiWriter,
    ),
)
FORMAT_NAMES: tuple[str, ...] = tuple(f.name for f in FORMATS)


def prediction_format(name: str) -> PredictionFormat:
    """The format called ``name``; TrainerError naming the known ones otherwise."""
    for entry in FORMATS:
        if entry.name == name:
            return entry
    raise TrainerError(f"unknown prediction format {name!r}; known: {', '.join(FORMAT_NAMES)}")
