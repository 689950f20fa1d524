"""A synthetic SemanticSTF root (train 2, val 2, test 1 frames), written once per session."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from superflow.synth.semanticstf import SyntheticStf, write_synthetic_semanticstf


@pytest.fixture(scope="session")
def synthetic_stf(tmp_path_factory: pytest.TempPathFactory) -> SyntheticStf:
    """The session's synthetic SemanticSTF (read-only: copy it with `stf_copy` to corrupt it)."""
    return write_synthetic_semanticstf(tmp_path_factory.mktemp("stf"), azimuth_steps=180)


@pytest.fixture()
def stf_copy(synthetic_stf: SyntheticStf, tmp_path: Path) -> Path:
    """A private copy of the synthetic `SemanticSTF/` folder that a test may corrupt."""
    root = tmp_path / "SemanticSTF"
    shutil.copytree(synthetic_stf.root, root)
    return root
