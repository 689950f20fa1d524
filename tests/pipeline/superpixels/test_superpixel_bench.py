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
    assert set(summary) == {"skimage_slic", "slic_fast", "slic_fast_full_res", "slic_fast_no_refine"}
    assert summary["skimage_slic"]["speedup"] == 1.0
    assert 0.0 < summary["slic_fast"]["asa"] <= 1.0
    assert "slic_fast vs skimage" in capsys.readouterr().out


def test_photo_source_measures_explained_variation_without_truth(bench, tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    # 7 images: the six photographs, then the JPEG noise that used to collapse the fast path.
    assert bench.main(["--images", "7", "--source", "photos", "--height", "90", "--width", "160",
                       "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    for name in ("skimage_slic", "slic_fast"):
        assert 0.0 < summary[name]["explained_variation"] < 1.0 and summary[name]["segments"] > 1
    assert np.isnan(summary["slic_fast"]["asa"])


def test_explained_variation_known_answers(bench) -> None:
    image = np.zeros((4, 6, 3), dtype=np.uint8)
    image[:, 3:] = 200
    halves = np.repeat((np.arange(6) >= 3)[None, :], 4, axis=0).astype(np.int64)
    assert bench.explained_variation(image, halves) == 1.0  # the segments are the two colours
    assert bench.explained_variation(image, np.zeros((4, 6), dtype=np.int64)) == 0.0  # one segment explains nothing
    columns = np.repeat(np.arange(6)[None, :] // 2, 4, axis=0)  # (0,0,1,1,2,2): the middle pair straddles the edge
    # Middle segment mean 100 against the image mean 100: it explains nothing of its 8 pixels' 8 * 100^2.
    assert abs(bench.explained_variation(image, columns) - 2 / 3) < 1e-12
