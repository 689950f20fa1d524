"""Shared pytest fixtures.

`tiny_world` is a small synthetic nuScenes-format dataset (1 scene, 5 keyframes, 50 LiDAR sweeps,
192x108 images), generated once per test session. Treat it as read-only: every test shares it.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import pytest

from superflow.synth.config import tiny_config
from superflow.synth.generate import generate_world


class TinyWorld(NamedTuple):
    """Where the tiny world lives: load it with `NuScenes(version, str(dataroot))`."""

    dataroot: Path
    version: str


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory: pytest.TempPathFactory) -> TinyWorld:
    """A session-wide tiny synthetic world (seed 0); see `superflow.synth.config.tiny_config`."""
    config = tiny_config(tmp_path_factory.mktemp("tiny_world"))
    generate_world(config)
    return TinyWorld(dataroot=config.out, version=config.version)
