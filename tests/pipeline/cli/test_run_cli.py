"""The `superflow-pipeline` commands end to end on tiny_world: run (with --limit), inspect (text and PNG),
validate, and --stage selecting one stage on a fresh output."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import pytest

from superflow.pipeline.tools.visualize import BOUNDARY_BGR
from tests.pipeline.run_helpers import cli_args, frames_rows, invoke, keyframe_tokens


@pytest.fixture(scope="module")
def limited(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> tuple[Path, str]:
    """A fresh CLI run of the first 2 keyframes: (output folder, what the command printed)."""
    out = tmp_path_factory.mktemp("cli") / "out"
    result = invoke(cli_args(tiny_world, out, "--limit", "2"))
    assert result.exit_code == 0, result.output
    return out, result.output


def test_run_exits_zero_and_prints_the_stage_table(limited: tuple[Path, str]) -> None:
    _, output = limited
    for stage in ("calibrate", "neighbours", "superpixels", "project", "unify", "sweeps", "features", "write"):
        assert stage in output
    assert "0 quarantined sample(s)" in output


def test_limit_two_writes_the_first_two_frames(limited: tuple[Path, str], tiny_world) -> None:
    out, _ = limited
    rows = frames_rows(out)
    assert [r["sample_token"] for r in rows] == keyframe_tokens(tiny_world)[:2]
    assert {r["status"] for r in rows} == {"ok"}
    # A limited run's triplets stop at the limit: the second frame has no next neighbour in its shard.
    assert rows[1]["next_sample_token"] is None


def test_validate_command_accepts_the_output(limited: tuple[Path, str]) -> None:
    out, _ = limited
    result = invoke(["validate", str(out)])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("OK: ")
    assert "samples ok 2, quarantined 0; shards checked 1" in result.output


def test_inspect_command_prints_summary_and_sample(limited: tuple[Path, str]) -> None:
    out, _ = limited
    first = frames_rows(out)[0]
    result = invoke(["inspect", str(out)])
    assert result.exit_code == 0, result.output
    for expected in ("samples: 2 ok, 0 quarantined (of 2)", "shards: 1", "scenes: 1", "superpixel backend: slic_fast",
                     "teacher: demo-random-init", "RANDOM-INIT", "feature dim: 64", "per sample (mean): points",
                     "points with a superpoint:", "on disk: shards", f"sample: {first['sample_token']}",
                     f"next {first['next_sample_token']}", "pairs per camera: CAM_FRONT"):
        assert expected in result.output, expected


def test_inspect_png_writes_a_readable_picture(limited: tuple[Path, str], tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    shutil.copytree(limited[0], out)
    # The run released the superpixel maps with the unit's other intermediates; as inspect's log says,
    # --stage superpixels --force brings them back (the stage asked for keeps its output).
    rerun = invoke(cli_args(tiny_world, out, "--limit", "2", "--stage", "superpixels", "--force"))
    assert rerun.exit_code == 0, rerun.output
    token = frames_rows(out)[1]["sample_token"]
    result = invoke(["inspect", str(out), "--sample", token, "--png", str(tmp_path / "png")])
    assert result.exit_code == 0, result.output
    png = tmp_path / "png" / f"{token}.png"
    assert f"png: {png}" in result.output
    image = cv2.imread(str(png))
    assert image is not None and image.shape[1] == 3 * 640 and image.shape[0] > 2 * 300
    assert (image == BOUNDARY_BGR).all(axis=-1).sum() > 1000  # superpixel boundaries were drawn


def test_inspect_unknown_sample_is_a_clear_error(limited: tuple[Path, str]) -> None:
    out, _ = limited
    result = invoke(["inspect", str(out), "--sample", "no-such-token"])
    assert result.exit_code != 0
    assert "'no-such-token' is not in" in result.output


def test_stage_option_runs_only_that_stage(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out, "--stage", "superpixels"))
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (out / "work" / "stages").iterdir()) == ["superpixels"]
    assert sorted(p.suffix for p in (out / "work" / "stages" / "superpixels").iterdir()) == [".json", ".npz"]
    assert not (out / "frames.parquet").exists() and not (out / "shards").exists()


def test_a_bogus_log_level_is_one_line() -> None:
    from click.testing import CliRunner

    from superflow.cli import pipeline_main

    result = CliRunner().invoke(pipeline_main, ["--log-level", "BOGUS", "run", "--help"])
    assert result.exit_code == 2 and "Invalid value for '--log-level'" in result.output, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
