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
])
def test_bad_values_are_refused_on_read(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=__import__("re").escape(message)):
        resolve_config(PipelineConfig, None, [override])


def test_every_backend_is_listed_and_accepted() -> None:
    assert set(SUPERPIXEL_BACKENDS) == {"slic", "slic_fast", "onnx", "feature_clusters", "synthetic_gt"}
    for backend in ("slic", "slic_fast", "feature_clusters", "synthetic_gt"):
        assert resolve_config(PipelineConfig, None, [f"superpixels.backend={backend}"]).superpixels.backend == backend


@pytest.mark.parametrize("override", ["calibrate.dt_s=nan", "calibrate.dt_s=-1", "superpixels.backend=slick"])
def test_the_run_command_refuses_before_writing_anything(tmp_path: Path, override: str) -> None:
    out = tmp_path / "out"
    result = invoke(["run", "--dataroot", str(tmp_path), "--version", "v1.0-mini", "--out", str(out),
                     "--scheduler", "sync", "--no-progress", override])
    assert result.exit_code != 0
    assert "Error:" in result.output and "Traceback" not in result.output
    assert not out.exists()
