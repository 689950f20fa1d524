"""Re-runs on tiny_world: an unchanged config skips every stage; a superpixel setting re-runs exactly the
stages downstream of `superpixels`."""

from __future__ import annotations

from pathlib import Path

import pytest

from superflow.pipeline.tools.validate import validate_output
from tests.pipeline.run_helpers import (actions, baseline_output, copy_output, frames_rows, kept_baseline_output, read_shard,
                                        run_sync)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def test_second_run_skips_every_stage(baseline: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    before = {p: p.stat().st_mtime_ns for p in (out / "work" / "stages").rglob("*")}
    result = run_sync(tiny_world, out)
    assert set(actions(result.summary).values()) == {"current"}
    assert result.summary.ok and result.frames_written
    assert {p: p.stat().st_mtime_ns for p in (out / "work" / "stages").rglob("*")} == before  # nothing rewritten
    assert frames_rows(out) == frames_rows(baseline)


def test_superpixel_setting_reruns_superpixels_and_downstream_only(tmp_path_factory: pytest.TempPathFactory, tiny_world,
                                                                   tmp_path: Path) -> None:
    baseline = kept_baseline_output(tmp_path_factory, tiny_world)  # the upstream outputs kept, so reusable
    out = copy_output(baseline, tmp_path / "out")
    # The default backend is slic_fast, whose SLIC parameters sit under superpixels.slic_fast.slic.
    result = run_sync(tiny_world, out, "superpixels.slic_fast.slic.n_segments=40", keep_intermediates=True)
    assert actions(result.summary) == {
        "calibrate": "current", "neighbours": "current", "project": "current",
        "superpixels": "run", "unify": "run", "sweeps": "run", "features": "run", "write": "run",
    }
    before = {r["sample_token"]: r["num_superpixels"] for r in frames_rows(baseline)}
    after = {r["sample_token"]: r["num_superpixels"] for r in frames_rows(out)}
    assert after.keys() == before.keys()
    assert all(after[t] < before[t] for t in before), (before, after)
    arrays, _ = read_shard(out / frames_rows(out)[0]["shard"])
    assert arrays["superpixels/point_count"].sum() > 0
    assert validate_output(out).ok


def test_superpixel_setting_on_a_released_folder_recomputes_what_the_changed_stages_read(baseline: Path, tiny_world,
                                                                                         tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")  # intermediates released: calibrate and project recomputed
    result = run_sync(tiny_world, out, "superpixels.slic_fast.slic.n_segments=40")
    assert actions(result.summary) == {
        "calibrate": "run", "neighbours": "run", "project": "run",
        "superpixels": "run", "unify": "run", "sweeps": "run", "features": "run", "write": "run",
    }
    assert validate_output(out).ok
    assert sorted(p.parent.name for p in (out / "work" / "stages").glob("*/*.npz")) == ["write"]
