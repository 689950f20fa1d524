"""benchmarks/bench_pooling.py on small photographs: its frozen per-pixel pooling (main's before issue 22),
pooling from pieces over the unified maps and the two stages as they run now give the same features,
and the script prints one row per case."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

_BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_pooling.py"


@pytest.fixture(scope="module")
def bench():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("bench_pooling", _BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_before_and_after_pool_the_same_features(bench) -> None:  # type: ignore[no-untyped-def]
    superpixels, demo_maps = bench.sample_inputs(96, 54)
    cases = bench.rows(superpixels, demo_maps)
    assert [(name, maps.feature_dim) for name, _, maps in cases] == [
        ("slic_fast", 64), ("slic_fast", 768), ("semantic", 64), ("semantic", 768)]
    for _, sample, maps in cases:
        superpoints = bench.superpoints_of(sample)
        for align_corners in (False, True):
            settings = bench.FeatureSettings(align_corners=align_corners)
            before = bench.before_pooled(sample, superpoints, maps, settings)
            after = bench.after_pooled(sample, superpoints, maps, settings)
            assert before.shape == (len(superpoints.table), maps.feature_dim) and np.abs(before).max() > 0
            np.testing.assert_allclose(after, before, atol=1e-6, rtol=0)
            stage = bench.after_pool_features(sample, superpoints, maps, settings).pooled
            np.testing.assert_array_equal(stage, after.astype(np.float16))


def test_main_prints_a_row_per_case(bench, capsys) -> None:  # type: ignore[no-untyped-def]
    assert bench.main(["--repeats", "1", "--width", "64", "--height", "36"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("slic_fast", "semantic"))]
    assert len(rows) == 8 and all(line.split("|")[3].strip().endswith("x") for line in rows)
