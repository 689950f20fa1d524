"""Shared fixtures: a small, valid shard and frame index built from the declarations themselves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from superflow.schemas import (
    CAMERA_CHANNELS,
    CLASS_NAMES,
    FRAMES,
    SHARD,
    shard_relpath,
    write_group,
    write_table,
)
from superflow.schemas.synthetic import random_group_data, random_table_data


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


def make_output_dir(root: Path, rng: np.random.Generator) -> dict[str, Any]:
    """Write frames.parquet + shards/shard-00000.zarr under `root`, consistent with each other.

    Returns the arrays written, keyed like the shard, plus "frames" (the frame columns).
    """
    arrays, attrs = random_group_data(SHARD, rng, samples=3, fixed_dims={"E": 8})
    samples = 3
    frames = random_table_data(FRAMES, rng, rows=samples)
    frames["sample_token"] = list(attrs["sample_tokens"])
    frames["shard"] = [shard_relpath(0)] * samples
    frames["index_in_shard"] = np.arange(samples, dtype=np.int32)
    frames["status"] = ["ok"] * samples
    frames["num_points"] = np.diff(arrays["points/offsets"]).astype(np.int32)
    frames["global_from_lidar"] = arrays["calib/global_from_lidar"]
    write_group(root / shard_relpath(0), SHARD, arrays, attrs)
    write_table(root / FRAMES.path, FRAMES, frames)
    return {**arrays, "frames": frames}
