"""The downstream path through the engine: `output.layout=scans` on the synthetic download writes the
labelled frames only (the others skipped and counted), with the 22 classes and the vehicle poses; a bad
segment quarantines its own frames and names why."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zarr
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.dag import RunOptions
from superflow.pipeline.datasets.waymo.adapter import WaymoAdapter
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.run.scans import scans_config
from superflow.schemas import FRAMES, read_table
from superflow.synth.waymo import SyntheticWaymo

from .conftest import FRAMES as FRAMES_PER_SEGMENT

SYNC = RunOptions(scheduler="sync", progress=False)


def test_scans_hold_the_labelled_frames_only(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> None:
    out = tmp_path / "scans"
    result = run_preprocess(scans_config("waymo", synthetic_waymo.root), out, SYNC)
    rows = read_table(out / "frames.parquet", FRAMES).to_pylist()
    adapter = WaymoAdapter(synthetic_waymo.root)
    labelled = [t for s in adapter.scenes() for t in s.sample_tokens if adapter.has_labels(t)]
    segments = sum(len(v) for v in synthetic_waymo.segments.values())
    assert [r["sample_token"] for r in rows] == labelled and len(labelled) == 2 * segments
    assert result.unlabelled_skipped == segments * FRAMES_PER_SEGMENT - len(labelled)
    assert all(r["status"] == "ok" and r["dataset"] == "waymo" for r in rows)
    first = rows[0]
    group = zarr.open_group(out / first["shard"], mode="r")
    assert list(group.attrs["class_names"]) == list(adapter.class_names) and len(group.attrs["class_names"]) == 22
    n = first["num_points"]
    scan = adapter.scan(adapter.record(first["sample_token"]))
    np.testing.assert_array_equal(group["points/xyz"][:n], scan.xyz)
    np.testing.assert_array_equal(group["points/label"][:n], scan.label)
    np.testing.assert_array_equal(group["calib/global_from_lidar"][0], synthetic_waymo.frame_poses[first["sample_token"]])
    # prev / next: the segment's other labelled frame (0.5 s away), as temporal voting takes them.
    assert first["next_sample_token"] == rows[1]["sample_token"] and rows[1]["prev_sample_token"] == first["sample_token"]


def test_a_broken_segment_quarantines_its_frames_only(waymo_copy: Path, tmp_path: Path) -> None:
    segment = sorted(p.stem for p in (waymo_copy / "training" / "vehicle_pose").glob("*.parquet"))[0]
    path = waymo_copy / "training" / "lidar_calibration" / f"{segment}.parquet"
    table = pq.read_table(path)
    name = "[LiDARCalibrationComponent].beam_inclination.values"
    values = [None if v is None else v[:-2] for v in table.column(name).to_pylist()]
    pq.write_table(table.set_column(table.schema.get_field_index(name), name, pa.array(values, pa.list_(pa.float64()))), path)
    (waymo_copy / "validation" / "lidar_pose").rename(waymo_copy / "validation" / "lidar_pose_moved")
    out = tmp_path / "scans"
    run_preprocess(scans_config("waymo", waymo_copy), out, SYNC)
    rows = read_table(out / "frames.parquet", FRAMES).to_pylist()
    by_segment: dict[str, set[str]] = {}
    for row in rows:
        by_segment.setdefault(row["scene_name"], set()).add(row["status"].split(":")[0])
    assert by_segment[segment] == {"quarantined"}
    bad = next(r for r in rows if r["scene_name"] == segment)
    assert "the range image has 20 rows but lidar_calibration of laser 1 stores 18 beam inclinations" in bad["status"]
    moved = next(r for r in rows if r["scene_name"] not in synthetic_names(waymo_copy, "training"))
    assert "has no lidar_pose component" in moved["status"] and moved["scene_name"] in moved["status"]
    healthy = [r for r in rows if r["scene_name"] in synthetic_names(waymo_copy, "training") and r["scene_name"] != segment]
    assert healthy and all(r["status"] == "ok" for r in healthy)


def synthetic_names(root: Path, split: str) -> set[str]:
    return {p.stem for p in (root / split / "vehicle_pose").glob("*.parquet")}


def test_the_command_line_says_what_it_skipped(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> None:
    out = tmp_path / "cli"
    result = CliRunner().invoke(pipeline_main, ["run", "--dataset", "waymo", "--dataroot", str(synthetic_waymo.root),
                                                "--out", str(out), "--scheduler", "sync", "--no-progress",
                                                "output.layout=scans", "dataset.split=validation"])
    assert result.exit_code == 0, result.output
    assert f"{FRAMES_PER_SEGMENT - 2} sample(s) without labels skipped" in result.output
    assert len(read_table(out / "frames.parquet", FRAMES)) == 2
