"""A reader refuses an artifact of another schema id or version and says which stage to re-run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zarr

from superflow.schemas import (
    FRAMES,
    SHARD,
    ArtifactNotFoundError,
    SchemaVersionError,
    check_table_file,
    open_group,
    read_table,
    write_group,
    write_table,
)
from superflow.synth.random_shards import random_table_data

RERUN = "superflow-pipeline run --stage write --force"


def test_table_of_a_newer_version_is_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "frames.parquet"
    write_table(path, dataclasses.replace(FRAMES, version=FRAMES.version + 1), random_table_data(FRAMES, rng))
    with pytest.raises(SchemaVersionError) as err:
        read_table(path, FRAMES)
    message = str(err.value)
    assert f"found schema superflow.frames v{FRAMES.version + 1}" in message
    assert f"expects superflow.frames v{FRAMES.version}" in message
    assert "'write' stage" in message and RERUN in message and str(path) in message


def test_table_of_another_id_is_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    path = tmp_path / "frames.parquet"
    write_table(path, dataclasses.replace(FRAMES, id="superflow.other"), random_table_data(FRAMES, rng))
    pattern = r"found schema superflow.other v1, this code expects superflow.frames v1"
    with pytest.raises(SchemaVersionError, match=pattern):
        check_table_file(path, FRAMES)


def test_foreign_parquet_without_metadata_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "frames.parquet"
    pq.write_table(pa.table({"sample_token": ["a"]}), path)
    with pytest.raises(SchemaVersionError, match="no SuperFlow schema id") as err:
        read_table(path, FRAMES)
    assert RERUN in str(err.value)


def test_group_of_an_older_version_is_refused(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, dataclasses.replace(SHARD, version=0), arrays, attrs)
    with pytest.raises(SchemaVersionError) as err:
        open_group(path, SHARD)
    message = str(err.value)
    assert "found schema superflow.shard v0" in message
    assert f"expects superflow.shard v{SHARD.version}" in message
    assert RERUN in message


def test_group_of_another_id_is_refused(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    group = zarr.open_group(path, mode="r+")
    group.attrs["schema_id"] = "superflow.features"
    pattern = f"found schema superflow.features v{SHARD.version}.*expects superflow.shard v{SHARD.version}"
    with pytest.raises(SchemaVersionError, match=pattern):
        open_group(path, SHARD)


def test_missing_artifacts_say_which_stage_builds_them(tmp_path: Path) -> None:
    with pytest.raises(ArtifactNotFoundError, match=RERUN):
        read_table(tmp_path / "frames.parquet", FRAMES)
    with pytest.raises(FileNotFoundError, match=RERUN):  # also a FileNotFoundError for plain callers
        open_group(tmp_path / "shard.zarr", SHARD)
