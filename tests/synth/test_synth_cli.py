"""`superflow-pipeline synth` writes a world the devkit loads, and rejects bad options with a message."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner
from nuscenes.nuscenes import NuScenes

from superflow.pipeline.cli import main


def test_cli_writes_a_loadable_world(tmp_path: Path) -> None:
    out = tmp_path / "world"
    args = ["synth", "--out", str(out), "--scenes", "1", "--keyframes", "2", "--image-size", "80x45",
            "--azimuth-steps", "90", "--seed", "3", "--version", "v1.0-mini"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    nusc = NuScenes("v1.0-mini", str(out), verbose=False)
    assert len(nusc.sample) == 2
    cam = nusc.get("sample_data", nusc.sample[0]["data"]["CAM_BACK"])
    assert (cam["width"], cam["height"]) == (80, 45)
    assert (out / "superflow_gt" / "v1.0-mini" / "tracks.json").is_file()


def test_cli_rejects_a_malformed_image_size(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["synth", "--out", str(tmp_path / "w"), "--image-size", "640by360"])
    assert result.exit_code != 0
    assert "WIDTHxHEIGHT" in result.output
    assert not (tmp_path / "w").exists()
