"""Releasing intermediates on the toy graph (dataset -> double -> total -> report): a consumed output is
deleted (its stage's file rewritten without it, or deleted with its last output), the unit stays up to
date, and a task that runs and reads a released output gets it recomputed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dag_toy_stages import CALLS_ENV, DATASET, STAGES, ToyConfig, TotalConfig, toy_units
from superflow.pipeline.dag import ArtifactStore, DatasetOutput, ExternalOutput, RunOptions, RunSummary, build_graph, run_pipeline
from superflow.pipeline.dag.release import release_units
from superflow.pipeline.base.errors import StageError

UNITS = toy_units(n_scenes=1, per_scene=4, max_samples=2)  # sc0-000 (s0, s1), sc0-001 (s2, s3)


def graph() -> Any:
    # "count" (total's other output) is not an intermediate: total's file keeps it once "sums" goes.
    return build_graph(STAGES, external_inputs=("dataset",), intermediates=("doubled", "sums"))


def run(out: Path, config: ToyConfig = ToyConfig(), **options: Any) -> RunSummary:
    return run_pipeline(graph(), UNITS, config=config, out_dir=out, externals={"dataset": DATASET},
                        options=RunOptions(scheduler=options.pop("scheduler", "sync"), progress=False, **options))


def sidecar(out: Path, stage: str, unit: str) -> dict[str, Any]:
    return json.loads((out / "stages" / stage / f"{unit}.json").read_text())


def stored(out: Path, stage: str, unit: str) -> dict[str, Any]:
    return ArtifactStore(out).read_outputs(stage, unit)


def calls(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    log = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS_ENV, str(log))
    return log


def called(log: Path) -> list[str]:
    lines = log.read_text().splitlines() if log.exists() else []
    log.unlink(missing_ok=True)
    return sorted(lines)


@pytest.mark.parametrize("scheduler", ["sync", "threads"])
def test_consumed_intermediates_are_released_and_the_rest_kept(tmp_path: Path, scheduler: str) -> None:
    kept, released = tmp_path / "kept", tmp_path / "released"
    run(kept, keep_intermediates=True)
    run(released, scheduler=scheduler)
    for unit in ("sc0-000", "sc0-001"):
        assert not (released / "stages" / "double" / f"{unit}.npz").exists()
        assert (kept / "stages" / "double" / f"{unit}.npz").exists()
        assert sidecar(released, "double", unit)["released"] == ["doubled"]
        assert sidecar(released, "double", unit)["has_data"] is False
        assert stored(released, "total", unit) == {"count": 2}  # rewritten without "sums"
        assert set(stored(kept, "total", unit)) == {"sums", "count"}
        assert sidecar(released, "total", unit)["data_bytes"] == (released / "stages" / "total" / f"{unit}.npz").stat().st_size
        assert stored(released, "report", unit) == stored(kept, "report", unit)
        assert sidecar(released, "report", unit)["released"] == []


def test_a_rerun_of_a_released_store_does_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run(tmp_path)
    log = calls(monkeypatch, tmp_path / "log")
    before = sorted(p.name for p in (tmp_path / "stages").rglob("*"))
    summary = run(tmp_path)
    assert called(log) == [] and all(s.units_run == 0 for s in summary.stages)
    assert sorted(p.name for p in (tmp_path / "stages").rglob("*")) == before


def test_a_deleted_final_output_recomputes_the_released_inputs_it_reads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run(tmp_path)
    expected = stored(tmp_path, "report", "sc0-001")
    (tmp_path / "stages" / "report" / "sc0-001.npz").unlink()
    log = calls(monkeypatch, tmp_path / "log")
    run(tmp_path)
    assert called(log) == ["double sc0-001", "report sc0-001", "total sc0-001"]
    assert stored(tmp_path, "report", "sc0-001") == expected
    assert not (tmp_path / "stages" / "double" / "sc0-001.npz").exists()  # released again


def test_force_of_a_stage_recomputes_its_released_inputs_and_keeps_its_output(tmp_path: Path,
                                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    run(tmp_path)
    log = calls(monkeypatch, tmp_path / "log")
    run(tmp_path, stage="total", force=True)
    assert called(log) == ["double sc0-000", "double sc0-001", "total sc0-000", "total sc0-001"]
    assert set(stored(tmp_path, "total", "sc0-000")) == {"sums", "count"}  # the stage asked for: kept to read
    assert not (tmp_path / "stages" / "double" / "sc0-000.npz").exists()  # what it read: released
    run(tmp_path)  # a plain run releases it: its reader is done
    assert called(log) == [] and stored(tmp_path, "total", "sc0-000") == {"count": 2}


def test_a_changed_setting_recomputes_the_released_outputs_its_stage_reads(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    run(tmp_path)
    log = calls(monkeypatch, tmp_path / "log")
    run(tmp_path, ToyConfig(total=TotalConfig(offset=10)))
    assert called(log) == ["double sc0-000", "double sc0-001", "report sc0-000", "report sc0-001",
                           "total sc0-000", "total sc0-001"]
    lines = stored(tmp_path, "report", "sc0-000")["summary"]["lines"]
    assert lines == ("s0:16.0:3", "s1:22.0:3")  # (0+1+2)*2 + 10, (1+2+3)*2 + 10


def test_release_units_cleans_a_kept_store_and_a_kill_between_sidecar_and_unlink(tmp_path: Path) -> None:
    run(tmp_path, keep_intermediates=True)
    store = ArtifactStore(tmp_path)
    assert release_units(graph(), store, {}, UNITS) == 4  # doubled and sums of two units
    assert release_units(graph(), store, {}, UNITS) == 0
    # A kill after the sidecar says released but before the file went: a plain run deletes the file.
    np.savez(tmp_path / "stages" / "double" / "sc0-000.npz", x=np.zeros(1))
    summary = run(tmp_path)
    assert all(s.units_run == 0 for s in summary.stages)
    assert not (tmp_path / "stages" / "double" / "sc0-000.npz").exists()
    # A kill after total's file was rewritten without "sums" but before its sidecar: the size differs,
    # so total is recomputed (not read wrong) and released again.
    np.savez(tmp_path / "stages" / "total" / "sc0-001.npz", x=np.zeros(100))
    summary = run(tmp_path)
    assert {s.stage: s.units_run for s in summary.stages} == {"double": 1, "total": 1, "report": 0}
    assert stored(tmp_path, "total", "sc0-001") == {"count": 2}


def test_a_reader_whose_sink_output_is_gone_keeps_its_inputs(tmp_path: Path) -> None:
    gone: set[str] = set()
    sink = ExternalOutput(write=lambda unit, value: {"unit": unit.unit_id}, present=lambda unit, record: unit.unit_id not in gone)
    sunk = build_graph(STAGES, external_inputs=("dataset",), external_outputs=("summary",), intermediates=("doubled", "sums"))
    options = RunOptions(scheduler="sync", progress=False)
    gone.add("sc0-000")  # the sink's output of sc0-000 is not in place once written: not verified
    run_pipeline(sunk, UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                 sinks={"summary": sink}, options=options)
    assert stored(tmp_path, "total", "sc0-000") == {"sums": stored(tmp_path, "total", "sc0-000")["sums"], "count": 2}
    assert stored(tmp_path, "total", "sc0-001") == {"count": 2}


def test_intermediates_the_graph_cannot_release_are_refused(tmp_path: Path) -> None:
    with pytest.raises(StageError, match="'count' is read by no stage"):
        build_graph(STAGES, external_inputs=("dataset",), intermediates=("count",))
    with pytest.raises(StageError, match="'nope' is not a stored output"):
        build_graph(STAGES, external_inputs=("dataset",), intermediates=("nope",))
    with pytest.raises(StageError, match="declares an intermediate"):
        run_pipeline(graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                     dataset_outputs={"all": DatasetOutput(output="sums", write=lambda units, values, rows: None)},
                     options=RunOptions(scheduler="sync", progress=False))
