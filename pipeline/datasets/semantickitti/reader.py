"""The SemanticKITTI root: `dataset/sequences/NN/` in, `KittiScan` records out, without the devkit.

Layout (FORMATS.md section 1): `sequences/NN/{velodyne/XXXXXX.bin, labels/XXXXXX.label, calib.txt,
poses.txt, times.txt}`; `labels/` exists only for 00-10. The indexing, poses (inv(Tr) @ P_i @ Tr, in
the LiDAR frame of the sequence's first scan) and label reading are the KITTI layout's
(`superflow.pipeline.datasets.kitti_layout.sequences`); this module holds SemanticKITTI's facts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from superflow.pipeline.datasets.kitti_layout.io import lidar_poses
from superflow.pipeline.datasets.kitti_layout.sequences import KittiScan, SequenceLayout, SequenceReader, scan_token
from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES, DATASET_NAME, LEARNING_MAP, SPLITS
from superflow.schemas.errors import ConfigError

__all__ = ["KittiScan", "SEMANTICKITTI_LAYOUT", "SemanticKittiReader", "kitti_layout", "lidar_poses", "scan_token"]


def kitti_layout(*, dataset: str = DATASET_NAME, title: str = "SemanticKITTI", labels_dir: str = "labels",
                 label_dirs: Mapping[str, str] | None = None) -> SequenceLayout:
    """SemanticKITTI's layout (calib, poses and times in every sequence), its label folders as given."""
    return SequenceLayout(
        dataset=dataset, title=title, splits=SPLITS, labels_dir=labels_dir, label_dirs=dict(label_dirs or {}),
        root_hint=f"the folder the {title} archives extract into",
        points_hint="extract data_odometry_velodyne into this root",
    )


SEMANTICKITTI_LAYOUT = kitti_layout()


class SemanticKittiReader(SequenceReader):
    """Reads one SemanticKITTI root into `KittiScan` records and labelled points.

    Args:
        root: the folder holding `sequences/` (the archives' `dataset/`), or the folder holding `dataset/`.
        learning_map: raw semantic id -> learning class (default: the yaml's `learning_map`, 19 classes).
        class_names: name of learning class i+1; required with a custom `learning_map`.
        labels_dir: the label folder inside each sequence.

    Raises:
        DatasetError: `root` holds no `sequences/` folder.
        ConfigError: a custom learning map without class names, or one that maps beyond them.
    """

    def __init__(
        self,
        root: Path | str,
        *,
        learning_map: Mapping[int, int] | None = None,
        class_names: Sequence[str] | None = None,
        labels_dir: str = "labels",
    ) -> None:
        if learning_map is None:
            learning_map = LEARNING_MAP
            class_names = CLASS_NAMES if class_names is None else class_names
        elif class_names is None:
            raise ConfigError("SemanticKittiReader: pass class_names together with a custom learning_map")
        layout = SEMANTICKITTI_LAYOUT if labels_dir == "labels" else kitti_layout(labels_dir=labels_dir)
        super().__init__(root, layout, learning_map=learning_map, class_names=class_names)

    @property
    def labels_dir(self) -> str:
        """The label folder inside each sequence."""
        return self.layout.labels_dir
