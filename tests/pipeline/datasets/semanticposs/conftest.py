"""A synthetic SemanticPOSS root (sequences 00 = train, 03 = valid, 2 scans each, the real 40 x 1800
range image), written once per session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.semanticposs import SyntheticPoss, write_synthetic_semanticposs


@pytest.fixture(scope="session")
def synthetic_poss(tmp_path_factory: pytest.TempPathFactory) -> SyntheticPoss:
    """The session's synthetic SemanticPOSS (read-only: copy it with `poss_copy` to corrupt it)."""
    return write_synthetic_semanticposs(tmp_path_factory.mktemp("poss"), sequences=("00", "03"), scans_per_sequence=2)


@pytest.fixture()
def poss_copy(synthetic_poss: SyntheticPoss, tmp_path: Path) -> Path:
    """A private copy of the synthetic root (the folder holding `sequences/`) that a test may corrupt."""
    root = tmp_path / "dataset"
    shutil.copytree(synthetic_poss.root, root)
    return root
