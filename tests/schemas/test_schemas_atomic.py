"""Artifacts appear under their final name only when complete; interrupted writes leave nothing there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import superflow.schemas.groups as groups_module
import superflow.schemas.tables as tables_module
from superflow.schemas import (
    FRAMES,
    SHARD,
    atomic_path,
    open_group,
    read_table,
    stale_temporaries,
    write_group,
    write_table,
)
from superflow.synth.random_shards import random_table_data


class _Crash(RuntimeError):
    pass


def test_successful_writes_leave_no_temporaries(tmp_path: Path, shard_data, rng: np.random.Generator) -> None:
    arrays, attrs = shard_data
    write_group(tmp_path / "shards" / "shard-00000.zarr", SHARD, arrays, attrs)
    write_table(tmp_path / "frames.parquet", FRAMES, random_table_data(FRAMES, rng))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frames.parquet", "shards"]
    assert [p.name for p in (tmp_path / "shards").iterdir()] == ["shard-00000.zarr"]
    assert stale_temporaries(tmp_path) == [] and stale_temporaries(tmp_path / "shards") == []


def test_rewriting_replaces_a_group_completely(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    write_group(path, SHARD, arrays, {**attrs, "teacher": "dinov2_vitb14"})
    assert open_group(path, SHARD).attrs["teacher"] == "dinov2_vitb14"
    assert [p.name for p in tmp_path.iterdir()] == ["shard.zarr"]


def test_interrupted_group_write_leaves_no_partial_artifact(
    tmp_path: Path, shard_data, monkeypatch: pytest.MonkeyPatch
) -> None:
    arrays, attrs = shard_data
    real = groups_module._write_array
    calls = {"n": 0}

    def crash_on_fifth(group, arr, data):  # a few arrays are on disk when the "process" dies
        calls["n"] += 1
        if calls["n"] == 5:
            raise _Crash("disk full")
        real(group, arr, data)

    monkeypatch.setattr(groups_module, "_write_array", crash_on_fifth)
    path = tmp_path / "shard.zarr"
    with pytest.raises(_Crash):
        write_group(path, SHARD, arrays, attrs)
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


def test_interrupted_rewrite_keeps_the_previous_artifact(
    tmp_path: Path, shard_data, monkeypatch: pytest.MonkeyPatch
) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    monkeypatch.setattr(groups_module, "_write_array", lambda *a: (_ for _ in ()).throw(_Crash("killed")))
    with pytest.raises(_Crash):
        write_group(path, SHARD, arrays, {**attrs, "teacher": "new"})
    group = open_group(path, SHARD)
    assert group.attrs["teacher"] == attrs["teacher"]
    np.testing.assert_array_equal(group["points/xyz"][...], arrays["points/xyz"])
    assert [p.name for p in tmp_path.iterdir()] == ["shard.zarr"]


def test_interrupted_table_write_keeps_the_previous_file(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "frames.parquet"
    first = random_table_data(FRAMES, rng, rows=2)
    write_table(path, FRAMES, first)

    def half_written(table, where, **kwargs):
        Path(where).write_bytes(b"PAR1 truncated")
        raise _Crash("killed mid-write")

    monkeypatch.setattr(tables_module.pq, "write_table", half_written)
    with pytest.raises(_Crash):
        write_table(path, FRAMES, random_table_data(FRAMES, rng, rows=3))
    assert read_table(path, FRAMES)["sample_token"].to_pylist() == first["sample_token"]
    assert [p.name for p in tmp_path.iterdir()] == ["frames.parquet"]


def test_a_killed_process_leaves_only_a_hidden_temporary(tmp_path: Path) -> None:
    """No cleanup runs on SIGKILL: what is left must be hidden, listed, and never the final name."""
    final = tmp_path / "shard.zarr"
    context = atomic_path(final)
    tmp = context.__enter__()  # entered and never exited, as a killed process would leave it
    tmp.mkdir()
    (tmp / "zarr.json").write_text("{}")
    assert not final.exists()
    assert stale_temporaries(tmp_path) == [tmp] and tmp.name.startswith(".shard.zarr.tmp-")
