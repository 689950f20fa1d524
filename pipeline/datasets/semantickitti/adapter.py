"""The SemanticKITTI adapter: `SemanticKittiReader` scans behind the protocol of
`superflow.pipeline.datasets.adapter` (the KITTI layout's `SequenceAdapter`). Camera-free: the
engine writes its scans layout."""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.datasets.kitti_layout.adapter import SequenceAdapter
from superflow.pipeline.datasets.semantickitti.reader import SemanticKittiReader


class SemanticKittiAdapter(SequenceAdapter):
    """The sequences of one SemanticKITTI root (those of the official `split`, or of `scenes`, if given).
    Poses: calib.txt's Tr and poses.txt (`has_poses`); ring 0 (a velodyne .bin has no beam index)."""

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = ()) -> None:
        super().__init__(SemanticKittiReader(dataroot), split=split, scenes=scenes)
