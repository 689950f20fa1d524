"""The synthetic world as the pipeline reads it: a nuScenes dataroot plus the per-camera annotation maps
the world writes beside its tables (`ground_truth.py`), for the `synthetic_gt` superpixel backend.

Everything but the maps is the production nuScenes adapter's (the world is written in that format and
read back through it), so the shards of `--dataset synthetic` name their dataset as the nuScenes
adapter does ("nuscenes/<version>"): for the trainer they are nuScenes-format shards. Its catalog entry
is `datasets.SYNTHETIC`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import MissingTableError
from superflow.pipeline.base.records import CameraFrame, CameraTruth
from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.datasets.nuscenes.adapter import NuScenesAdapter
from superflow.synth.ground_truth import camera_gt_paths, gt_root, load_camera_labels


class SyntheticAdapter(NuScenesAdapter):
    """One synthetic world (`dataroot` holds `<version>/` and `superflow_gt/<version>/`)."""

    def __init__(self, dataroot: Path | str, version: str, *, num_sweeps: int, scenes: tuple[str, ...] = ()) -> None:
        super().__init__(dataroot, version, num_sweeps=num_sweeps, scenes=scenes)
        if not gt_root(self.reader.dataroot, version).is_dir():
            raise MissingTableError(f"{self.reader.dataroot} has no {gt_root(self.reader.dataroot, version)}: it is not a "
                                    "synthetic world (regenerate it with `superflow-pipeline synth`), or read it as "
                                    "--dataset nuscenes, which needs no annotation maps")

    def camera_truth(self, camera: CameraFrame) -> CameraTruth:
        """The world's class and object-id maps of the camera, classes mapped as the LiDAR labels are."""
        raw, instance = load_camera_labels(self.reader.dataroot, self.reader.version, camera.sample_data_token)
        class_map = self.reader.labels16(raw.ravel()).reshape(raw.shape).astype(np.int16)
        return CameraTruth(class_map=class_map, instance=instance.astype(np.int32))

    def input_stamp(self, token: str) -> Any:
        """The nuScenes stamp plus the (size, mtime_ns) of the annotation maps of the sample's cameras."""
        stamp = super().input_stamp(token)
        root = self.reader.dataroot
        for key, row in stamp["rows"].items():
            if key.startswith("sample_data/") and row is not None and row.get("fileformat") != "pcd":
                stamp["files"].extend(file_stat(p, root) for p in camera_gt_paths(root, self.reader.version, row["token"]))
        return stamp
