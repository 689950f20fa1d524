"""A synthetic Waymo v2 download (bucket layout: training/ with 2 segments, validation/ with 1, 10 frames
each, frames 0 and 5 labelled), written once per session.

Known answers: `SyntheticWaymo.truth[token][(laser, return)]` is every range-image pixel's true point in
its frame's vehicle frame (row-major), `frame_poses` each frame's vehicle pose, `cameras` the rig.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.waymo import SyntheticWaymo, write_synthetic_waymo

FRAMES = 10


@pytest.fixture(scope="session")
def synthetic_waymo(tmp_path_factory: pytest.TempPathFactory) -> SyntheticWaymo:
    """The session's synthetic Waymo download (read-only: copy it with `waymo_copy` to corrupt it)."""
    return write_synthetic_waymo(tmp_path_factory.mktemp("waymo"), frames=FRAMES)


@pytest.fixture()
def waymo_copy(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> Path:
    """A private copy of the synthetic download's root that a test may corrupt."""
    root = tmp_path / "waymo"
    shutil.copytree(synthetic_waymo.root, root)
    return root
