"""A catalog entry for a dataset without poses, for the tests of the scans layout's `poses` attribute:
SemanticKITTI's adapter with `has_poses = False`, whose records carry the identity (as the protocol
says such a dataset's must) and whose outputs name the dataset `kitti-poseless`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from superflow.pipeline.base.records import KeyframeRecord
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry, AdapterOptions
from superflow.pipeline.datasets.semantickitti.adapter import SemanticKittiAdapter

NAME = "kitti-poseless"


class PoselessKittiAdapter(SemanticKittiAdapter):
    """SemanticKITTI read as if it had no poses."""

    has_poses = False

    def __init__(self, dataroot: Path | str) -> None:
        super().__init__(dataroot)

    @property
    def name(self) -> str:
        return NAME

    def record(self, token: str) -> KeyframeRecord:
        return dataclasses.replace(super().record(token), global_from_lidar=np.eye(4))


def _open(options: AdapterOptions) -> PoselessKittiAdapter:
    return PoselessKittiAdapter(options.dataroot)


POSELESS = AdapterEntry(NAME, "SemanticKITTI without its poses (tests only)", ("sequences/*/calib.txt",), _open)
WITH_POSELESS: tuple[AdapterEntry, ...] = (*ADAPTERS, POSELESS)
