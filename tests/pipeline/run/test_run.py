"""End to end on tiny_world: a sync run gives a valid output that plain zarr/pyarrow/dask read, a
distributed cluster gives the same shards, and dt_s picks the temporal neighbours."""

from __future__ import annotations

from pathlib import Path

import dask.array as da
import dask.dataframe as dd
import numpy as np
import pytest
import zarr
from tests.pipeline.run_helpers import (
    assert_same_output,
    baseline_output,
    kept_baseline_output,
    copy_output,
    frames_rows,
    keyframe_tokens,
    tiny_config,
)

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.tools.validate import validate_output
from superflow.schemas import CAMERA_CHANNELS


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def test_sync_run_is_valid_with_one_ok_row_per_keyframe(baseline: Path, tiny_world) -> None:
    report = validate_output(baseline)
    assert report.ok, report.format()
    assert (report.samples_ok, report.samples_quarantined, report.shards_checked) == (5, 0, 1)
    rows = frames_rows(baseline)
    assert [r["sample_token"] for r in rows] == keyframe_tokens(tiny_world)
    assert {r["status"] for r in rows} == {"ok"}
    assert [r["index_in_shard"] for r in rows] == list(range(5))
    # The teacher override in run_helpers.FAST changed only the input size: still the demo teacher.
    assert {r["teacher"] for r in rows} == {"demo-random-init"}
    assert (baseline / "config.yaml").is_file()


def test_shards_open_with_plain_zarr(baseline: Path) -> None:
    rows = frames_rows(baseline)
    group = zarr.open_group(baseline / rows[0]["shard"], mode="r")
    assert group.attrs["schema_id"] == "superflow.shard"
    assert group.attrs["sample_tokens"] == [r["sample_token"] for r in rows]
    assert group.attrs["camera_channels"] == list(CAMERA_CHANNELS)
    offsets = group["points/offsets"][...]
    assert offsets.shape == (6,) and offsets[-1] == group["points/xyz"].shape[0]
    assert np.diff(offsets).tolist() == [r["num_points"] for r in rows]
    assert group["points/xyz"].dtype == np.float32
    assert group["features/pooled"].shape[1] == group.attrs["feature_dim"]


def test_dask_recipe_of_the_shard_doc(baseline: Path) -> None:
    """The out-of-core recipe of docs/SHARDS.md, on a real output."""
    df = dd.read_parquet(baseline / "frames.parquet", columns=["sample_token", "shard", "num_points", "status"])
    per_shard = df[df.status == "ok"].groupby("shard").num_points.sum().compute()
    rows = frames_rows(baseline)
    assert per_shard.to_dict() == {rows[0]["shard"]: sum(r["num_points"] for r in rows)}
    xyz_all = da.from_zarr(str(baseline / rows[0]["shard"]), component="points/xyz")
    lower, upper = da.compute(xyz_all.min(axis=0), xyz_all.max(axis=0))
    xyz = zarr.open_group(baseline / rows[0]["shard"], mode="r")["points/xyz"][...]
    np.testing.assert_array_equal(lower, xyz.min(axis=0))
    np.testing.assert_array_equal(upper, xyz.max(axis=0))


def test_neighbours_are_adjacent_keyframes_at_half_a_second(baseline: Path) -> None:
    rows = frames_rows(baseline)
    tokens = [r["sample_token"] for r in rows]
    assert [r["prev_sample_token"] for r in rows] == [None, *tokens[:-1]]
    assert [r["next_sample_token"] for r in rows] == [*tokens[1:], None]


def test_neighbours_are_two_keyframes_away_at_one_second(tmp_path_factory: pytest.TempPathFactory, tiny_world,
                                                         tmp_path: Path) -> None:
    out = copy_output(kept_baseline_output(tmp_path_factory, tiny_world), tmp_path / "out")  # stage reuse needs them
    result = run_preprocess(tiny_config(tiny_world, "calibrate.dt_s=1.0"), out,
                            RunOptions(scheduler="sync", progress=False, keep_intermediates=True))
    # dt_s is only in the neighbours stage's slice: nothing but it and write re-runs.
    ran = {s.stage for s in result.summary.stages if s.units_run}
    assert ran == {"neighbours", "write"}
    rows = frames_rows(out)
    tokens = [r["sample_token"] for r in rows]
    assert [r["prev_sample_token"] for r in rows] == [None, None, *tokens[:-2]]
    assert [r["next_sample_token"] for r in rows] == [*tokens[2:], None, None]
    assert validate_output(out).ok


def test_distributed_cluster_gives_the_sync_shards(baseline: Path, tiny_world, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster:
        options = RunOptions(scheduler=cluster.scheduler_address, progress=False)
        result = run_preprocess(tiny_config(tiny_world), tmp_path / "out", options)
    assert result.summary.ok
    assert {s.units_run for s in result.summary.stages} == {1}
    assert_same_output(baseline, tmp_path / "out")
