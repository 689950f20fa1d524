"""`FrameRow` and `frames_columns`: in step with FRAMES, written and read back, quarantined rows."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from superflow.schemas import FRAMES, QUARANTINED_PREFIX, STATUS_OK, FrameRow, SchemaError, frames_columns
from superflow.schemas import read_table, write_table


def _row(i: int = 0, **changes: object) -> FrameRow:
    pose = np.eye(4)
    pose[:3, 3] = (i, 2.5 * i, -1.0)
    values: dict[str, object] = dict(
        sample_token=f"tok-{i}", scene_token="scene-a", scene_name="scene-0001", dataset="nuscenes/v1.0-mini",
        timestamp_us=1_600_000_000_000_000 + i, shard="shards/shard-00000.zarr", index_in_shard=i,
        prev_sample_token=f"tok-{i - 1}" if i else None, next_sample_token=None, num_points=100 + i,
        num_dense_points=300 + i, num_superpixels=7, global_from_lidar=pose, superpixel_backend="slic",
        teacher="demo-random-init", status=STATUS_OK,
    )
    values.update(changes)
    return FrameRow(**values)  # type: ignore[arg-type]


def test_fields_are_the_frames_columns_in_order() -> None:
    assert [f.name for f in dataclasses.fields(FrameRow)] == [c.name for c in FRAMES.columns]


def test_optional_fields_are_the_nullable_columns() -> None:
    optional = [f.name for f in dataclasses.fields(FrameRow) if "None" in str(f.type)]
    assert optional == [c.name for c in FRAMES.columns if c.nullable]


def test_columns_write_and_read_back(tmp_path: Path) -> None:
    rows = [_row(0), _row(1), FrameRow.quarantined("tok-9", "points: empty\nsweep", dataset="nuscenes/v1.0-mini")]
    columns = frames_columns(rows)
    assert list(columns) == [c.name for c in FRAMES.columns]
    assert columns["global_from_lidar"].shape == (3, 16) and columns["global_from_lidar"].dtype == np.float64
    write_table(tmp_path / "frames.parquet", FRAMES, columns)
    back = read_table(tmp_path / "frames.parquet", FRAMES).to_pylist()
    assert [FrameRow(**r) for r in back] == rows
    assert back[1]["global_from_lidar"][3] == 1.0 and back[1]["global_from_lidar"][7] == 2.5  # row-major
    assert back[1]["prev_sample_token"] == "tok-0" and back[0]["prev_sample_token"] is None


def test_no_rows_give_an_empty_table(tmp_path: Path) -> None:
    columns = frames_columns([])
    assert columns["global_from_lidar"].shape == (0, 16)
    write_table(tmp_path / "frames.parquet", FRAMES, columns)
    assert read_table(tmp_path / "frames.parquet", FRAMES).num_rows == 0


def test_quarantined_row() -> None:
    row = FrameRow.quarantined(
        "tok-3", "write: bad\r\nvalue\nhere", dataset="d/v", scene_name="scene-0003", superpixel_backend="slic"
    )
    assert row.status == QUARANTINED_PREFIX + "write: bad value here"
    assert (row.shard, row.index_in_shard, row.num_points, row.num_dense_points, row.num_superpixels) == ("", -1, 0, 0, 0)
    assert row.global_from_lidar == tuple(np.eye(4).ravel())
    assert (row.prev_sample_token, row.next_sample_token, row.scene_token, row.teacher) == (None, None, "", "")
    assert (row.scene_name, row.superpixel_backend, row.timestamp_us) == ("scene-0003", "slic", 0)


def test_pose_is_stored_as_16_floats_from_either_shape() -> None:
    flat = _row(2, global_from_lidar=tuple(np.asarray(_row(2).global_from_lidar)))
    assert flat == _row(2) and hash(flat) == hash(_row(2))
    with pytest.raises(SchemaError, match=r"'tok-0': global_from_lidar needs 16 values.*\(3, 3\)"):
        _row(0, global_from_lidar=np.eye(3))


def test_integer_fields_take_numpy_integers_but_not_floats() -> None:
    row = _row(0, num_points=np.int64(12), index_in_shard=np.int32(0))
    assert row.num_points == 12 and type(row.num_points) is int
    with pytest.raises(SchemaError, match=r"num_points must be an integer, got 1.5"):
        _row(0, num_points=1.5)


def test_status_must_be_ok_or_quarantined() -> None:
    with pytest.raises(SchemaError, match=r"status 'failed'"):
        _row(0, status="failed")
