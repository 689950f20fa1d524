"""Smoke test of benchmarks/bench_superpixels.py on one small image (the real run is 1600x900)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

_BENCH = Path(__file__).resolve().parents[3] / "benchmarks" / "bench_superpixels.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_superpixels", _BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_blocky_scenes_are_deterministic_and_fully_labelled(bench) -> None:
    image, truth = bench.render_blocky_scene(3, 180, 320)
    again, truth_again = bench.render_blocky_scene(3, 180, 320)
    assert image.shape == (180, 320, 3) and image.dtype == np.uint8 and truth.shape == (180, 320)
    np.testing.assert_array_equal(image, again)
    np.testing.assert_array_equal(truth, truth_again)
    assert len(np.unique(truth)) > 10


def test_benchmark_runs_and_writes_its_summary(bench, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "summary.json"
    assert bench.main(["--images", "1", "--height", "180", "--width", "320", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert set(summary) == {"skimage_slic", "slic_fast", "slic_fast_no_refine"}
    assert summary["skimage_slic"]["speedup"] == 1.0
    assert 0.0 < summary["slic_fast"]["asa"] <= 1.0
    assert "slic_fast vs skimage" in capsys.readouterr().out
