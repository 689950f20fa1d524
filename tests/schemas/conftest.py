"""Shared fixtures: a small, valid shard built from the declarations themselves."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from superflow.schemas import CAMERA_CHANNELS, CLASS_NAMES, SHARD
from superflow.synth.random_shards import random_group_data


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def shard_data(rng: np.random.Generator) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, attrs) of a valid 3-sample shard with the real camera and class names."""
    return random_group_data(
        SHARD,
        rng,
        samples=3,
        fixed_dims={"E": 8},
        attrs={"camera_channels": list(CAMERA_CHANNELS), "class_names": list(CLASS_NAMES)},
    )
