"""Bad pipeline config values are refused when the config is read, before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from superflow.pipeline.run.settings import SUPERPIXEL_BACKENDS, PipelineConfig
from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from tests.pipeline.run_helpers import invoke


@pytest.mark.parametrize("override, message", [
    ("calibrate.dt_s=nan", "'calibrate.dt_s' must be a finite number"),
    ("calibrate.dt_s=inf", "'calibrate.dt_s' must be a finite number"),
    ("calibrate.dt_s=-0.5", "calibrate.dt_s must be > 0 seconds"),
    ("calibrate.dt_s=0", "calibrate.dt_s must be > 0 seconds"),
    ("superpixels.backend=slick", "unknown superpixels.backend 'slick'; known backends: feature_clusters, onnx, slic, slic_fast, synthetic_gt"),
    ("sweeps.num_sweeps=-3", "sweeps.num_sweeps must be >= 0 (previous sweeps per keyframe), got -3"),
    ("features.teacher.input_size=[0,0]", "features.teacher.input_size must be (H, W) with sides >= 1, got [0, 0]"),
])
def test_bad_values_are_refused_on_read(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=__import__("re").escape(message)):
        resolve_config(PipelineConfig, None, [override])


def test_every_backend_is_listed_and_accepted() -> None:
    assert set(SUPERPIXEL_BACKENDS) == {"slic", "slic_fast", "onnx", "feature_clusters", "synthetic_gt"}
    for backend in ("slic", "slic_fast", "feature_clusters", "synthetic_gt"):
        assert resolve_config(PipelineConfig, None, [f"superpixels.backend={backend}"]).superpixels.backend == backend


@pytest.mark.parametrize("override", ["calibrate.dt_s=nan", "calibrate.dt_s=-1", "superpixels.backend=slick",
                                      "sweeps.num_sweeps=-3", "features.teacher.input_size=[0,0]"])
def test_the_run_command_refuses_before_writing_anything(tmp_path: Path, override: str) -> None:
    out = tmp_path / "out"
    result = invoke(["run", "--dataroot", str(tmp_path), "--version", "v1.0-mini", "--out", str(out),
                     "--scheduler", "sync", "--no-progress", override])
    assert result.exit_code != 0
    assert "Error:" in result.output and "Traceback" not in result.output
    assert not out.exists()


@pytest.mark.parametrize("device, message", [
    ("cuda:7", r"features.teacher.device='cuda:7': this machine has \d+ CUDA device\(s\) torch can use; set "
               r"features.teacher.device=cpu"),
    ("bogus", r"features.teacher.device='bogus' is not a torch device .*; set features.teacher.device=cpu"),
    ("meta", r"features.teacher.device='meta': only cpu and cuda\[:N\] teachers are supported"),
])
def test_a_teacher_device_this_machine_lacks_stops_the_run_in_one_line(tiny_world, tmp_path: Path, device: str,
                                                                        message: str) -> None:
    from tests.pipeline.run_helpers import cli_args

    out = tmp_path / "out"
    result = invoke(cli_args(tiny_world, out, f"features.teacher.device={device}"))
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    assert __import__("re").search(message, result.output), result.output
    assert not (out / "frames.parquet").exists() and not list(out.glob("shards/*.zarr"))
