"""validate_output on a real tiny_world output, then on copies broken in known ways: every break is
reported, naming the file, the sample and what to re-run."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr

from superflow.pipeline.tools.validate import ValidationReport, validate_output
from superflow.schemas import FRAMES, write_table
from tests.pipeline.run_helpers import baseline_output, copy_output, frames_rows, invoke


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def edit_frames(out: Path, edit: Callable[[list[dict[str, Any]]], None]) -> None:
    """Rewrite frames.parquet (schema-valid) after `edit` changed its rows in place."""
    rows = frames_rows(out)
    edit(rows)
    columns = {c.name: [r[c.name] for r in rows] for c in FRAMES.columns}
    columns["global_from_lidar"] = np.asarray(columns["global_from_lidar"], dtype=np.float64)
    write_table(out / "frames.parquet", FRAMES, columns)


def problems_with(report: ValidationReport, *words: str) -> list[str]:
    return [p for p in report.problems if all(w in p for w in words)]


def test_real_output_is_valid(baseline: Path) -> None:
    report = validate_output(baseline)
    assert report.ok and not report.notes, report.format()
    assert report.format().startswith(f"OK: {baseline}")


@pytest.fixture(scope="module")
def broken(baseline: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[ValidationReport, list[str]]:
    """A copy with one break per sample; returns its report and the sample tokens."""
    out = copy_output(baseline, tmp_path_factory.mktemp("broken") / "out")
    tokens = [r["sample_token"] for r in frames_rows(out)]

    def edit(rows: list[dict[str, Any]]) -> None:
        rows[0]["num_points"] += 1
        rows[4]["prev_sample_token"] = "not-a-frame"

    edit_frames(out, edit)
    shard = zarr.open_group(out / "shards" / "shard-00000.zarr", mode="r+")
    m = np.diff(shard["superpixels/offsets"][...])
    p0, d0, pair0 = (int(shard[f"{g}/offsets"][i]) for g, i in (("points", 2), ("dense", 1), ("pairs", 3)))
    shard["points/superpoint"][p0] = m[2]  # one past the last superpixel of sample 2
    m0 = int(shard["superpixels/offsets"][2])
    shard["superpixels/point_count"][m0] = shard["superpixels/point_count"][m0] + 1
    shard["dense/xyz"][d0] = shard["dense/xyz"][d0] + np.float32(1.0)  # sample 1's dense cloud no longer starts with its keyframe
    width = int(shard["calib/image_size"][3, int(shard["pairs/camera"][pair0]), 0])
    shard["pairs/uv"][pair0] = np.array([width + 5.0, 10.0], dtype=np.float32)  # sample 3: outside the image
    return validate_output(out), tokens


def test_each_break_is_reported_with_its_sample(broken: tuple[ValidationReport, list[str]]) -> None:
    report, tokens = broken
    assert not report.ok
    assert problems_with(report, "num_points", tokens[0], "--stage write --force")
    assert problems_with(report, "prev_sample_token", tokens[4], "not-a-frame")
    assert problems_with(report, "points/superpoint outside [-1, M_i)", tokens[2], "--from-stage unify --force")
    assert problems_with(report, "point_count", tokens[2], "not the count of its points")
    assert problems_with(report, "dense points", tokens[1], "--from-stage sweeps --force")
    assert problems_with(report, "pairs/uv outside", tokens[3], "--from-stage project --force")
    assert len(report.problems) == 6, report.format()
    assert report.format().startswith("FAILED (6 problem(s))")


def test_index_in_shard_must_match_the_sample_tokens(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    tokens = [r["sample_token"] for r in frames_rows(out)]

    def swap(rows: list[dict[str, Any]]) -> None:
        rows[0]["index_in_shard"], rows[1]["index_in_shard"] = 1, 0

    edit_frames(out, swap)
    report = validate_output(out)
    assert problems_with(report, "index_in_shard 1", tokens[0], f"has {tokens[1]} there")
    assert problems_with(report, "index_in_shard 0", tokens[1], f"has {tokens[0]} there")


def test_quarantined_row_must_not_point_into_a_shard(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    token = frames_rows(out)[2]["sample_token"]

    def quarantine(rows: list[dict[str, Any]]) -> None:
        rows[2]["status"] = "quarantined:made up"

    edit_frames(out, quarantine)
    report = validate_output(out)
    assert problems_with(report, f"quarantined sample {token} has shard 'shards/shard-00000.zarr' and index_in_shard 2")
    assert problems_with(report, token, "is stored but has no ok row")
    assert problems_with(report, token, "no stage recorded a quarantine")


def test_schema_version_mismatch_names_the_stage_to_rerun(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    table = pq.read_table(out / "frames.parquet")
    meta = {**table.schema.metadata, b"superflow.schema_version": b"99"}
    pq.write_table(table.replace_schema_metadata(meta), out / "frames.parquet")
    report = validate_output(out)
    assert not report.ok
    assert problems_with(report, "found schema superflow.frames v99", "superflow-pipeline run --stage write --force")
    result = invoke(["validate", str(out)])
    assert result.exit_code == 1 and "superflow.frames v99" in result.output


def test_missing_artifacts_are_problems(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    shutil.rmtree(out / "shards" / "shard-00000.zarr")
    (out / "manifest.parquet").unlink()
    report = validate_output(out)
    assert problems_with(report, "shard-00000.zarr: no such Zarr group")
    assert problems_with(report, "manifest.parquet: no such Parquet file", "re-run")


def test_unreferenced_shard_is_only_a_note(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    shutil.copytree(out / "shards" / "shard-00000.zarr", out / "shards" / "shard-00007.zarr")
    report = validate_output(out)
    assert report.ok, report.format()
    assert len(report.notes) == 1 and "shard-00007.zarr is not referenced" in report.notes[0]


def test_a_label_or_camera_past_the_shard_s_own_classes_and_cameras(baseline: Path, tmp_path: Path) -> None:
    """Shard v3 bounds labels by len(class_names) and camera indices by len(camera_channels), on read too."""
    out = copy_output(baseline, tmp_path / "out")
    shard = zarr.open_group(out / "shards" / "shard-00000.zarr", mode="r+")
    classes, cameras = len(shard.attrs["class_names"]), len(shard.attrs["camera_channels"])
    shard["points/label"][0] = classes + 1
    shard["pairs/camera"][0] = cameras
    report = validate_output(out)
    assert problems_with(report, "points/label holds values in", f"declared [0, {classes}]")
    assert problems_with(report, "pairs/camera holds values in", f"declared [0, {cameras - 1}]")
