"""write_table and read_table refuse tables that break their declaration, naming the column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from superflow.schemas import FRAMES, MANIFEST, SchemaError, read_table, write_table
from superflow.synth.random_shards import random_table_data


def _refused(tmp_path: Path, data, pattern: str, spec=FRAMES) -> None:
    path = tmp_path / spec.path
    with pytest.raises(SchemaError, match=pattern):
        write_table(path, spec, data)
    assert not path.exists()


def test_missing_column(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    del data["teacher"]
    _refused(tmp_path, data, r"missing column\(s\) \['teacher'\]")


def test_undeclared_column(tmp_path: Path, rng: np.random.Generator) -> None:
    data = {**random_table_data(FRAMES, rng), "weather": ["rain"] * 5}
    _refused(tmp_path, data, r"undeclared column 'weather'")


def test_nulls_in_a_non_null_column(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["scene_name"] = ["scene-0061", None, "scene-0103", "scene-0553", "scene-0655"]
    _refused(tmp_path, data, r"column 'scene_name' is not nullable but holds 1 null")


def test_nulls_in_a_nullable_column_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(MANIFEST, rng, rows=3)
    data["reason"] = [None, "too few points", None]
    write_table(tmp_path / "manifest.parquet", MANIFEST, data)
    assert read_table(tmp_path / "manifest.parquet", MANIFEST)["reason"].to_pylist() == data["reason"]


def test_numpy_dtype_must_match_exactly(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["num_points"] = data["num_points"].astype(np.int64)
    _refused(tmp_path, data, r"column 'num_points' is declared int32 but got numpy int64")


def test_lossy_python_values_are_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["timestamp_us"] = [1.5, 2.0, 3.0, 4.0, 5.0]
    _refused(tmp_path, data, r"column 'timestamp_us' is declared int64 but got double values")
    data["timestamp_us"] = [1, 2, 3, 4, 5]
    data["scene_name"] = [1, 2, 3, 4, 5]
    _refused(tmp_path, data, r"column 'scene_name' is declared string but got int64 values")
    data["scene_name"] = ["a"] * 5
    data["num_points"] = [2**40] * 5
    _refused(tmp_path, data, r"column 'num_points' cannot be stored as int32")


def test_python_lists_convert_to_declared_types(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["num_points"] = [10, 20, 30, 40, 50]  # Python ints infer int64; in range, so int32 is safe
    data["global_from_lidar"] = [np.eye(4).ravel().tolist()] * 5
    write_table(tmp_path / "frames.parquet", FRAMES, data)
    table = read_table(tmp_path / "frames.parquet", FRAMES)
    assert table["num_points"].type == pa.int32()
    assert table["num_points"].to_pylist() == [10, 20, 30, 40, 50]
    assert table["global_from_lidar"].to_pylist()[0] == np.eye(4).ravel().tolist()


def test_wrong_arrow_type_in_a_table(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["global_from_lidar"] = data["global_from_lidar"].tolist()
    table = pa.table(data)
    table = table.set_column(
        table.schema.get_field_index("index_in_shard"), "index_in_shard", pa.array(range(5), pa.int64())
    )
    _refused(tmp_path, table, r"column 'index_in_shard' has type int64, superflow.frames declares int32")


def test_fixed_size_list_width(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["global_from_lidar"] = np.zeros((5, 3, 4))
    _refused(tmp_path, data, r"column 'global_from_lidar' needs \(R, 16\) float64 values, got \(5, 3, 4\)")


def test_choices(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(FRAMES, rng)
    data["status"] = ["ok", "quarantined:no lidarseg", "ok", "broken", "ok"]
    _refused(tmp_path, data, r"column 'status' holds 'broken'; allowed: \['ok', 'quarantined:\*'\]")


def test_columns_of_different_lengths(tmp_path: Path, rng: np.random.Generator) -> None:
    data = random_table_data(MANIFEST, rng, rows=3)
    data["stage"] = ["write"] * 2
    _refused(tmp_path, data, r"columns have different lengths", spec=MANIFEST)


def test_read_checks_types_and_nulls_of_files_written_elsewhere(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    """A file with the right schema id but hand-made content is still checked on open."""
    path = tmp_path / "manifest.parquet"
    good = pa.table(random_table_data(MANIFEST, rng, rows=2))
    meta = MANIFEST.arrow_schema().metadata
    nulls = good.set_column(0, "sample_token", pa.array([None, "b"], pa.string()))
    pq.write_table(nulls.replace_schema_metadata(meta), path)
    with pytest.raises(SchemaError, match=r"column 'sample_token' is not nullable but holds 1 null"):
        read_table(path, MANIFEST)
    wrong = good.set_column(2, "fingerprint", pa.array([1, 2], pa.int64()))
    pq.write_table(wrong.replace_schema_metadata(meta), path)
    pattern = r"column 'fingerprint' has type int64, superflow.manifest declares string"
    with pytest.raises(SchemaError, match=pattern):
        read_table(path, MANIFEST)
    with pytest.raises(SchemaError, match=r"has no column 'nope'"):
        read_table(path, MANIFEST, columns=["nope"])


def test_read_tables_merges_per_worker_files_and_refuses_a_stale_one(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    import dataclasses

    from superflow.schemas import SchemaVersionError, read_tables

    paths = [tmp_path / f"manifest-{w}.parquet" for w in range(3)]
    for w, path in enumerate(paths):
        write_table(path, MANIFEST, random_table_data(MANIFEST, rng, rows=w + 1))
    merged = read_tables(paths, MANIFEST)
    assert merged.num_rows == 6 and merged.schema.metadata[b"superflow.schema_id"] == b"superflow.manifest"
    assert read_tables([], MANIFEST).num_rows == 0
    write_table(paths[1], dataclasses.replace(MANIFEST, version=0), random_table_data(MANIFEST, rng))
    with pytest.raises(SchemaVersionError, match="manifest-1.parquet: found schema superflow.manifest v0"):
        read_tables(paths, MANIFEST)
