"""Checks the kitti-family adapters' tests share: a run through the one engine from the command line,
the stored scans read back, and the quarantine of a scan whose point file is not whole records."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.schemas import FRAMES, open_group, read_table
from superflow.schemas.scans import SCANS


def run_pipeline(dataset: str, dataroot: Path, out: Path, *overrides: str) -> tuple[int, str, list[dict]]:
    """`superflow-pipeline run --dataset D --dataroot R --out O` (sync, no progress): exit code, output and
    the frames.parquet rows (empty when none was written)."""
    args = ["run", "--dataset", dataset, "--dataroot", str(dataroot), "--out", str(out), "--scheduler", "sync",
            "--no-progress", *overrides]
    result = CliRunner().invoke(pipeline_main, args)
    rows = read_table(out / "frames.parquet", FRAMES).to_pylist() if (out / "frames.parquet").is_file() else []
    return result.exit_code, result.output, rows


def stored_scan(out: Path, row: dict) -> dict[str, Any]:
    """The arrays and attributes the scans layout stored for one frames.parquet row."""
    group = open_group(out / row["shard"], SCANS)
    i = row["index_in_shard"]
    assert group.attrs["sample_tokens"][i] == row["sample_token"]
    lo, hi = group["points/offsets"][i:i + 2]
    arrays: dict[str, Any] = {name: group[f"points/{name}"][lo:hi] for name in ("xyz", "intensity", "ring", "label")}
    arrays["global_from_lidar"] = group["calib/global_from_lidar"][i]
    arrays["class_names"] = list(group.attrs["class_names"])
    return arrays


def assert_run_equals_adapter(out: Path, rows: list[dict], adapter: Any) -> None:
    """Every row is ok, in the adapter's scene/time order, and stores exactly what the adapter loads."""
    tokens = [t for scene in adapter.scenes() for t in scene.sample_tokens]
    assert [r["sample_token"] for r in rows] == tokens
    for row in rows:
        assert row["status"] == "ok", row["status"]
        assert row["dataset"] == adapter.name
        scan = adapter.scan(adapter.record(row["sample_token"]))
        stored = stored_scan(out, row)
        assert row["num_points"] == len(scan.xyz)
        np.testing.assert_array_equal(stored["xyz"], scan.xyz)
        np.testing.assert_array_equal(stored["intensity"], scan.intensity)
        np.testing.assert_array_equal(stored["ring"], scan.ring)
        np.testing.assert_array_equal(stored["label"], scan.label)
        pose = adapter.record(row["sample_token"]).global_from_lidar
        np.testing.assert_array_equal(stored["global_from_lidar"], pose)
        assert stored["class_names"] == list(adapter.class_names)


def truncate(path: Path, drop_bytes: int) -> None:
    """Cut the last `drop_bytes` bytes of a file."""
    path.write_bytes(path.read_bytes()[:-drop_bytes])


def assert_only_quarantined(rows: list[dict], token: str, *fragments: str) -> None:
    """Exactly `token` is quarantined (by the points stage), its status holding every fragment."""
    bad = [r for r in rows if r["status"] != "ok"]
    assert [r["sample_token"] for r in bad] == [token], [r["status"] for r in bad]
    assert bad[0]["status"].startswith("quarantined:points:"), bad[0]["status"]
    for fragment in fragments:
        assert fragment in bad[0]["status"], (fragment, bad[0]["status"])
