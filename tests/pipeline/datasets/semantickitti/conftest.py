"""A synthetic SemanticKITTI root (sequences 00, 08 with labels, 11 without), written once per session.

Known answers: `SyntheticKitti.lidar_poses` are the true LiDAR poses velo(0)_from_velo(i) and
`SyntheticKitti.cam0_from_velo` the true Tr, so the reader's inv(Tr) @ P_i @ Tr must give them back.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti

SEQUENCES = ("00", "08", "11")
SCANS = 2


@pytest.fixture(scope="session")
def synthetic_kitti(tmp_path_factory: pytest.TempPathFactory) -> SyntheticKitti:
    """The session's synthetic SemanticKITTI (read-only: copy it with `kitti_copy` to corrupt it)."""
    return write_synthetic_kitti(tmp_path_factory.mktemp("kitti"), sequences=SEQUENCES, scans_per_sequence=SCANS,
                                 azimuth_steps=180)


@pytest.fixture()
def kitti_copy(synthetic_kitti: SyntheticKitti, tmp_path: Path) -> Path:
    """A private copy of the synthetic root (the folder holding `sequences/`) that a test may corrupt."""
    root = tmp_path / "dataset"
    shutil.copytree(synthetic_kitti.root, root)
    return root
