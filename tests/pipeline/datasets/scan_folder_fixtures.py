"""Session fixtures: the synthetic RELLIS-3D, SynLiDAR, DAPS-3D and Synth4D datasets, written once and
read-only (a test that corrupts files copies one with `copy_of`). A dataset folder's conftest imports the
ones it uses; the wrong-layout tests use each other's."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.daps3d import SyntheticDaps3d, write_synthetic_daps3d
from superflow.synth.rellis3d import SyntheticRellis3d, write_synthetic_rellis3d
from superflow.synth.synlidar import SyntheticSynLidar, write_synthetic_synlidar
from superflow.synth.synth4d import SyntheticSynth4d, write_synthetic_synth4d


@pytest.fixture(scope="session")
def rellis3d(tmp_path_factory: pytest.TempPathFactory) -> SyntheticRellis3d:
    """Sequences 00000 and 00001, scans 100, 101, 103 each, a 64 x 64 grid."""
    return write_synthetic_rellis3d(tmp_path_factory.mktemp("rellis3d"), columns=64)


@pytest.fixture(scope="session")
def synlidar(tmp_path_factory: pytest.TempPathFactory) -> SyntheticSynLidar:
    """Sequences 00, 01, 04 of 3 scans each."""
    return write_synthetic_synlidar(tmp_path_factory.mktemp("synlidar"), columns=90)


@pytest.fixture(scope="session")
def daps3d(tmp_path_factory: pytest.TempPathFactory) -> SyntheticDaps3d:
    """DAPS-1 sequences 00 and 08 of 3 scans each, and DAPS-2's three sequences of one scan."""
    return write_synthetic_daps3d(tmp_path_factory.mktemp("daps3d"), columns=64, daps2=True)


@pytest.fixture(scope="session")
def synth4d(tmp_path_factory: pytest.TempPathFactory) -> SyntheticSynth4d:
    """kitti_synth towns Town03 and Town10HD, frames 0, 1, 2, 10, 11 (unpadded names)."""
    return write_synthetic_synth4d(tmp_path_factory.mktemp("synth4d"), columns=64)


def copy_of(root: Path, tmp_path: Path) -> Path:
    """A private copy of a synthetic dataset's root (same folder name) that a test may corrupt."""
    return Path(shutil.copytree(root, tmp_path / root.name))
