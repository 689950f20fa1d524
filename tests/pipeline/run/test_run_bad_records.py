"""A bad table record quarantines the samples whose records use it, in every stage that reads it; the
other samples are written and validate; the run exits 1 naming them (issue 12, item 1)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import logging

import pyarrow.parquet as pq
import pytest

from superflow.pipeline.tools.validate import validate_output
from superflow.schemas import QUARANTINED_PREFIX
from tests.conftest import TinyWorld
from tests.pipeline.run_helpers import cli_args, frames_rows, invoke, keyframe_tokens, run_sync
from tests.pipeline.world_edits import edit_table, keyframe_rows, row, table, world_copy


class Case(NamedTuple):
    bad: tuple[int, ...]  # keyframe indices whose records the edit breaks
    reason: str  # a part of the reason every bad sample's frame row must hold
    token: str  # the broken row's token, which the reason must name


def nan_sensor_rotation(world: TinyWorld) -> Case:
    """A NaN in CAM_BACK's calibrated_sensor rotation: every sample of the scene uses that sensor."""
    cs = keyframe_rows(world, keyframe_tokens(world)[0])["CAM_BACK"]["calibrated_sensor_token"]
    edit_table(world, "calibrated_sensor", lambda rows: row(rows, cs)["rotation"].__setitem__(1, float("nan")))
    return Case((0, 1, 2, 3, 4), "calibrated_sensor", cs)


def non_unit_ego_quaternion(world: TinyWorld) -> Case:
    pose = keyframe_rows(world, keyframe_tokens(world)[2])["CAM_FRONT"]["ego_pose_token"]
    edit_table(world, "ego_pose", lambda rows: row(rows, pose).__setitem__("rotation", [2.0, 0.0, 0.0, 0.0]))
    return Case((2,), "ego_pose", pose)


def missing_sweep_ego_pose(world: TinyWorld) -> Case:
    """The ego pose of the sweep just before keyframe 3 is gone: only keyframe 3 uses that sweep."""
    lidar = keyframe_rows(world, keyframe_tokens(world)[3])["LIDAR_TOP"]
    sweep = row(table(world, "sample_data"), lidar["prev"])
    edit_table(world, "ego_pose", lambda rows: [r for r in rows if r["token"] != sweep["ego_pose_token"]])
    return Case((3,), "ego_pose record", sweep["ego_pose_token"])


def nan_lidar_ego_pose(world: TinyWorld) -> Case:
    pose = keyframe_rows(world, keyframe_tokens(world)[1])["LIDAR_TOP"]["ego_pose_token"]
    edit_table(world, "ego_pose", lambda rows: row(rows, pose)["translation"].__setitem__(0, float("nan")))
    return Case((1,), "ego_pose", pose)


def filename_outside_dataroot(world: TinyWorld) -> Case:
    sd = keyframe_rows(world, keyframe_tokens(world)[4])["CAM_BACK"]["token"]
    edit_table(world, "sample_data", lambda rows: row(rows, sd).__setitem__("filename", "../../etc/passwd"))
    return Case((4,), "outside the dataroot", sd)


def missing_sensor_calibration(world: TinyWorld) -> Case:
    """CAM_FRONT's calibrated_sensor row is gone: every sample of the scene has that camera."""
    cs = keyframe_rows(world, keyframe_tokens(world)[0])["CAM_FRONT"]["calibrated_sensor_token"]
    edit_table(world, "calibrated_sensor", lambda rows: [r for r in rows if r["token"] != cs])
    return Case((0, 1, 2, 3, 4), "calibrated_sensor record", cs)


CASES: dict[str, Callable[[TinyWorld], Case]] = {
    "missing_sensor_calibration": missing_sensor_calibration,
    "nan_sensor_rotation": nan_sensor_rotation,
    "non_unit_ego_quaternion": non_unit_ego_quaternion,
    "missing_sweep_ego_pose": missing_sweep_ego_pose,
    "nan_lidar_ego_pose": nan_lidar_ego_pose,
    "filename_outside_dataroot": filename_outside_dataroot,
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_record_quarantines_only_its_samples(name: str, tiny_world: TinyWorld, tmp_path: Path) -> None:
    world = world_copy(tiny_world, tmp_path / "world")
    case = CASES[name](world)
    out = tmp_path / "out"
    result = invoke(cli_args(world, out))
    tokens = keyframe_tokens(world)
    bad = {tokens[i] for i in case.bad}
    assert result.exit_code == 1, result.output
    assert "This is a bug" not in result.output and "Traceback" not in result.output
    assert f"{len(bad)} quarantined sample(s)" in result.output  # samples, not (stage, sample) pairs
    assert all(t in result.output for t in bad)
    assert f"reasons in {out / 'manifest.parquet'}" in result.output
    rows = {r["sample_token"]: r for r in frames_rows(out)}
    assert list(rows) == tokens
    for token in tokens:
        status = rows[token]["status"]
        if token in bad:
            assert status.startswith(QUARANTINED_PREFIX) and case.reason in status and case.token in status, status
        else:
            assert status == "ok", status
    # Every stage that reads the dataset meets the record and says so; the stages after them skip it.
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    for stage in ("calibrate", "neighbours", "superpixels"):
        states = {r["sample_token"]: r for r in manifest if r["stage"] == stage}
        assert {t for t, r in states.items() if r["status"] == "quarantined"} == bad, stage
        assert all(case.token in states[t]["reason"] for t in bad), stage
    if len(bad) < len(tokens):
        report = validate_output(out)
        assert report.ok, report.format()
        assert (report.samples_ok, report.samples_quarantined) == (len(tokens) - len(bad), len(bad))


def test_a_bad_neighbour_is_a_missing_neighbour(tiny_world: TinyWorld, tmp_path: Path) -> None:
    """Keyframe 2's record is bad: 1 and 3 lose that side, as with any quarantined neighbour."""
    world = world_copy(tiny_world, tmp_path / "world")
    non_unit_ego_quaternion(world)
    out = tmp_path / "out"
    assert invoke(cli_args(world, out)).exit_code == 1
    tokens = keyframe_tokens(world)
    rows = {r["sample_token"]: r for r in frames_rows(out)}
    assert rows[tokens[1]]["next_sample_token"] is None and rows[tokens[3]]["prev_sample_token"] is None
    assert rows[tokens[0]]["next_sample_token"] == tokens[1] and rows[tokens[4]]["prev_sample_token"] == tokens[3]


def test_warning_and_summary_name_the_same_manifest(tiny_world: TinyWorld, tmp_path: Path,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    world = world_copy(tiny_world, tmp_path / "world")
    nan_lidar_ego_pose(world)
    out = tmp_path / "out"
    with caplog.at_level(logging.WARNING):
        summary = run_sync(world, out).summary
    manifest = str(out / "manifest.parquet")
    assert summary.manifest == manifest
    warnings = [r.getMessage() for r in caplog.records if "quarantined" in r.getMessage()]
    assert warnings == [f"1 sample(s) quarantined; reasons in {manifest}"]
    assert len(summary.quarantined) == 3 and len(summary.quarantined_samples) == 1  # 3 stages, 1 sample
    assert "(also in neighbours, superpixels)" in summary.format()
