"""`superflow-pipeline synth` writes a world the devkit loads, and rejects bad options with a message."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner
from nuscenes.nuscenes import NuScenes

from superflow.cli import pipeline_main as main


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


def test_run_reads_the_world_with_its_maps_as_synthetic_and_without_them_as_nuscenes(tiny_world, tmp_path: Path) -> None:
    """`make preprocess DATASET=synthetic ARGS=superpixels.backend=synthetic_gt`: semantic shards named as
    nuScenes ones; the same world read as --dataset nuscenes has no maps, so every sample is quarantined."""
    from superflow.schemas import FRAMES, QUARANTINED_PREFIX, STATUS_OK, read_table
    from tests.pipeline.run_helpers import FAST, invoke

    common = ["--dataroot", str(tiny_world.dataroot), "--version", tiny_world.version, "--scheduler", "sync",
              "--no-progress", "--limit", "2", *FAST, "superpixels.backend=synthetic_gt"]
    good = invoke(["run", "--dataset", "synthetic", "--out", str(tmp_path / "synthetic"), *common])
    assert good.exit_code == 0, good.output
    rows = read_table(tmp_path / "synthetic" / "frames.parquet", FRAMES).to_pylist()
    assert [(r["status"], r["dataset"], r["superpixel_backend"]) for r in rows[:2]] == \
        [(STATUS_OK, f"nuscenes/{tiny_world.version}", "synthetic_gt")] * 2
    plain = invoke(["run", "--dataset", "nuscenes", "--out", str(tmp_path / "plain"), *common])
    assert plain.exit_code == 1
    rows = read_table(tmp_path / "plain" / "frames.parquet", FRAMES).to_pylist()
    assert all(r["status"].startswith(QUARANTINED_PREFIX) and "no per-camera annotation maps" in r["status"]
               for r in rows[:2])
