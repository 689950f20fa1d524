"""A synthetic ScribbleKITTI root (train 00 with scribbles, valid 08 dense, test 11 unlabelled), written
once per session, and a plain SemanticKITTI root (no scribbles) for the wrong-layout tests."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti
from superflow.synth.scribblekitti import SyntheticScribbleKitti, write_synthetic_scribblekitti

SEQUENCES = ("00", "08", "11")
SCANS = 2


@pytest.fixture(scope="session")
def synthetic_scribble(tmp_path_factory: pytest.TempPathFactory) -> SyntheticScribbleKitti:
    """The session's synthetic ScribbleKITTI (read-only: copy it with `scribble_copy` to corrupt it)."""
    return write_synthetic_scribblekitti(tmp_path_factory.mktemp("scribble"), sequences=SEQUENCES,
                                         scans_per_sequence=SCANS, azimuth_steps=180)


@pytest.fixture()
def scribble_copy(synthetic_scribble: SyntheticScribbleKitti, tmp_path: Path) -> Path:
    """A private copy of the synthetic root (the folder holding `sequences/`) that a test may corrupt."""
    root = tmp_path / "dataset"
    shutil.copytree(synthetic_scribble.root, root)
    return root


@pytest.fixture(scope="session")
def plain_kitti(tmp_path_factory: pytest.TempPathFactory) -> SyntheticKitti:
    """A SemanticKITTI root without scribbles (sequence 00, one scan)."""
    return write_synthetic_kitti(tmp_path_factory.mktemp("plain_kitti"), sequences=("00",), scans_per_sequence=1,
                                 azimuth_steps=64, beams=32)
