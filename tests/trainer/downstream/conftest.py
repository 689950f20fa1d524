"""Session-wide tiny scans folders for the downstream tests (copy before writing into one)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from tests.trainer.downstream.helpers import write_scans_folder

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def scans_master(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 static scenes x 3 scans x 400 points, classes road / car / pole (read-only)."""
    return write_scans_folder(tmp_path_factory.mktemp("scans_master"))


@pytest.fixture
def scans_dir(scans_master: Path, tmp_path: Path) -> Path:
    """A private copy of `scans_master` (tests may write split files into it)."""
    return Path(shutil.copytree(scans_master, tmp_path / "scans"))
