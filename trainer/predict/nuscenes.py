"""nuScenes-lidarseg results folder, as the devkit's `LidarSegEval` and `validate_submission` read it.

Layout (nuscenes-devkit ``eval/lidarseg``, 1.2.0)::

    OUT/lidarseg/<split>/<lidar_sample_data_token>_lidarseg.bin   one uint8 per point of the keyframe's
                                                                  .pcd.bin, in its order: the 16-class
                                                                  index 1..16 (0, ignore, is never written)
    OUT/<split>/submission.json                                   {"meta": {"use_camera", "use_lidar",
                                                                  "use_radar", "use_map", "use_external"}},
                                                                  every value a bool

A file is named by the LIDAR_TOP sample_data token of the keyframe, which the scans folder does not
store (it names samples): the tables of ``--dataroot`` give it (``sample_data.json`` keyframes whose
calibrated sensor is LIDAR_TOP's), and the keyframe's .pcd.bin proves the stored points are its points
(`base.check_original_points`). The learning classes of a nuScenes scans folder are the benchmark's 16 in
its order (`superflow.schemas.CLASS_NAMES`), so a prediction is written as it is.

Meta defaults: the network reads the LiDAR only, so ``use_lidar`` is true and the others false. Whether a
backbone pretrained against an image teacher trained on other data counts as ``use_external`` is for the
benchmark's rules to say: set it with ``--meta use_external=true``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from superflow.schemas import CLASS_NAMES
from superflow.trainer.atomic import atomic_write_json
from superflow.trainer.downstream.scans import Scan, ScanRef
from superflow.trainer.errors import TrainerError
from superflow.trainer.predict.base import PredictContext, check_name, check_original_points, write_labels

logger = logging.getLogger(__name__)

NAME = "nuscenes-lidarseg"
LIDAR_CHANNEL = "LIDAR_TOP"
META_DEFAULTS: dict[str, bool] = {
    "use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False,
}
_POINT_COLUMNS = 5  # .pcd.bin: x, y, z, intensity, ring


def lidar_keyframes(dataroot: Path, version: str) -> dict[str, tuple[str, str]]:
    """sample token -> (LIDAR_TOP sample_data token, its file relative to ``dataroot``), every keyframe."""
    tables = dataroot / version
    sensors = {r["token"] for r in _table(tables, "sensor") if r["channel"] == LIDAR_CHANNEL}
    calibrated = {r["token"] for r in _table(tables, "calibrated_sensor") if r["sensor_token"] in sensors}
    return {r["sample_token"]: (r["token"], r["filename"]) for r in _table(tables, "sample_data")
            if r["is_key_frame"] and r["calibrated_sensor_token"] in calibrated}


def _table(folder: Path, name: str) -> list[dict[str, Any]]:
    path = folder / f"{name}.json"
    if not path.is_file():
        raise TrainerError(f"{path}: no such nuScenes table; pass the --dataroot that holds {folder.name}/")
    logger.info("reading %s", path)
    return json.loads(path.read_text(encoding="utf-8"))


class NuScenesLidarsegWriter:
    """Writes ``lidarseg/<split>/<token>_lidarseg.bin`` per scan and ``<split>/submission.json`` at the end."""

    def __init__(self, context: PredictContext) -> None:
        index = context.index
        if not index.dataset.startswith("nuscenes/"):
            raise TrainerError(f"{NAME} writes nuScenes results; {index.root} holds {index.dataset!r} scans "
                               "(SemanticKITTI: --format semantickitti)")
        if index.class_names != CLASS_NAMES:
            raise TrainerError(f"{NAME} writes the 16 nuScenes-lidarseg classes {list(CLASS_NAMES)}; "
                               f"{index.root} labels {list(index.class_names)}")
        if context.dataroot is None:
            raise TrainerError(f"{NAME} names each file by the keyframe's LIDAR_TOP sample_data token, which only "
                               "the dataset's tables hold: pass --dataroot (the folder the scans were written from)")
        if context.split is None:
            raise TrainerError(f"{NAME} writes lidarseg/<split>/: pass --split, the split these scans are "
                               "(e.g. val, test, mini_val)")
        unknown = sorted(set(context.meta) - set(META_DEFAULTS))
        if unknown:
            raise TrainerError(f"--meta {unknown}: submission.json's meta holds only {sorted(META_DEFAULTS)}")
        self.split = check_name(context.split, "--split")
        self.dataroot = context.dataroot
        self.out = context.out
        self.meta = {**META_DEFAULTS, **context.meta}
        self.version = index.dataset.split("/", 1)[1]
        self.keyframes = lidar_keyframes(context.dataroot, self.version)

    def write(self, ref: ScanRef, scan: Scan, labels: NDArray[np.int64]) -> Path:
        found = self.keyframes.get(ref.token)
        if found is None:
            raise TrainerError(f"sample {ref.token} is no keyframe of {self.dataroot / self.version}; pass the "
                               "--dataroot the scans were written from")
        token, filename = found
        check_original_points(scan, self.dataroot / filename, _POINT_COLUMNS)
        if labels.size and (int(labels.min()) < 1 or int(labels.max()) > len(CLASS_NAMES)):
            raise TrainerError(f"scan {ref.token}: predictions must be classes 1..{len(CLASS_NAMES)}")
        return write_labels(self.out / "lidarseg" / self.split / f"{token}_lidarseg.bin", labels.astype(np.uint8))

    def close(self) -> list[Path]:
        path = self.out / self.split / "submission.json"
        atomic_write_json({"meta": self.meta}, path)
        return [path]
