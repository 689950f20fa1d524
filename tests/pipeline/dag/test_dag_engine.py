"""run_pipeline on toy stages (sync scheduler): skipping, staleness, selection, quarantine, manifest."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from dag_toy_stages import DATASET, DOUBLE, TOTAL, DoubleConfig, ToyConfig, TotalConfig, sample_value, toy_graph, toy_units
from superflow.schemas.config import resolve_config
from superflow.pipeline.dag import (
    MANIFEST_FILE,
    ArtifactStore,
    DatasetOutput,
    ExternalInput,
    RunOptions,
    RunSummary,
    Stage,
    StageContext,
    build_graph,
    read_manifest,
    run_pipeline,
)
from superflow.pipeline.base.errors import StageError
from superflow.schemas.errors import ConfigError, SchemaVersionError

UNITS = toy_units()  # sc0-000 (s0,s1) sc0-001 (s2,s3) sc0-002 (s4), sc1-000 (s5,s6) sc1-001 (s7,s8) sc1-002 (s9)


def run(out: Path, config: ToyConfig = ToyConfig(), graph: Any = None, units: Any = UNITS, **options: Any) -> RunSummary:
    return run_pipeline(
        graph or toy_graph(),
        units,
        config=config,
        out_dir=out,
        externals={"dataset": DATASET},
        options=RunOptions(scheduler=options.pop("scheduler", "sync"), progress=False, **options),
    )


def finished_at(out: Path) -> dict[str, float]:
    store = ArtifactStore(out)
    stamps = {}
    for path in sorted((out / "stages").glob("*/*.json")):
        sidecar = store.read_sidecar(path.parent.name, path.stem)
        assert sidecar is not None
        stamps[f"{path.parent.name}/{path.stem}"] = sidecar.finished_at
    return stamps


def rerun_tasks(before: dict[str, float], after: dict[str, float]) -> set[str]:
    return {k for k in after if before.get(k) != after[k]}


def test_full_run_writes_correct_outputs_and_manifest(tmp_path: Path) -> None:
    summary = run(tmp_path)
    assert summary.ok
    assert [s.stage for s in summary.stages] == ["double", "total", "report"]
    assert all(s.units_run == 6 and s.samples_run == 10 and s.samples_ok == 10 for s in summary.stages)
    store = ArtifactStore(tmp_path)
    doubled = store.read_outputs("double", "sc0-001")["doubled"]
    assert list(doubled) == ["s2", "s3"]
    np.testing.assert_array_equal(doubled["s3"], 2 * sample_value("s3"))
    total = store.read_outputs("total", "sc0-001")
    assert total["count"] == 2 and total["sums"]["s3"] == np.float64(2 * (3 + 4 + 5))
    assert store.read_outputs("report", "sc1-002")["summary"] == {"lines": ("s9:60.0:3",), "unit": "sc1-002"}
    table = read_manifest(tmp_path / MANIFEST_FILE)
    assert table.column_names == ["sample_token", "unit", "stage", "fingerprint", "status", "reason"]
    assert table.num_rows == 30
    assert set(table.column("status").to_pylist()) == {"ok"}
    assert set(table.column("reason").to_pylist()) == {None}


def test_second_run_skips_everything(tmp_path: Path) -> None:
    run(tmp_path)
    before = finished_at(tmp_path)
    summary = run(tmp_path)
    assert all(s.units_run == 0 and s.units_current == 6 and s.samples_ok == 10 for s in summary.stages)
    assert finished_at(tmp_path) == before
    # The table says which counts are this run's and which the selection's, so "0 run, 10 ok" reads right.
    header, columns, first = summary.format().splitlines()[:3]
    assert header.split() == ["units", "samples", "whole", "selection"]
    assert columns.split()[:7] == ["stage", "run", "current", "run", "ok", "quar.", "skip"]
    assert first.split()[1:7] == ["0", "6", "0", "10", "0", "0"]
    assert "samples run: given to the stage" in summary.format()


def test_changed_config_slice_makes_the_stage_and_downstream_stale(tmp_path: Path) -> None:
    run(tmp_path)
    before = finished_at(tmp_path)
    run(tmp_path, ToyConfig(total=TotalConfig(offset=1)))
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"total", "report"}
    assert ArtifactStore(tmp_path).read_outputs("total", "sc0-000")["sums"]["s0"] == 2 * (0 + 1 + 2) + 1
    before = finished_at(tmp_path)
    run(tmp_path, ToyConfig(double=DoubleConfig(factor=3.0), total=TotalConfig(offset=1)))
    assert len(rerun_tasks(before, finished_at(tmp_path))) == 18


def test_version_bump_makes_the_stage_and_downstream_stale(tmp_path: Path) -> None:
    run(tmp_path)
    before = finished_at(tmp_path)
    graph = build_graph([DOUBLE, dataclasses.replace(TOTAL, version=2), toy_graph().stage("report")], external_inputs=("dataset",))
    run(tmp_path, graph=graph)
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"total", "report"}


def test_stage_option_runs_what_it_needs_and_nothing_downstream(tmp_path: Path) -> None:
    summary = run(tmp_path, stage="total")
    assert [s.stage for s in summary.stages] == ["double", "total"]
    assert not (tmp_path / "stages" / "report").exists()
    before = finished_at(tmp_path)
    run(tmp_path, stage="total", force=True)  # force recomputes the target only, not its inputs
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"total"}


def test_from_and_to_stage_with_force(tmp_path: Path) -> None:
    run(tmp_path)
    before = finished_at(tmp_path)
    run(tmp_path, from_stage="total", force=True)
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"total", "report"}
    before = finished_at(tmp_path)
    run(tmp_path, to_stage="total", force=True)
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"double", "total"}


def test_deleted_upstream_output_is_only_rebuilt_when_something_needs_it(tmp_path: Path) -> None:
    run(tmp_path)
    for path in (tmp_path / "stages" / "double").glob("sc0-000.*"):
        path.unlink()
    before = finished_at(tmp_path)
    run(tmp_path, stage="report")  # report is current, so its missing grand-input is not needed
    assert not (tmp_path / "stages" / "double" / "sc0-000.json").exists()
    run(tmp_path, stage="total", force=True)
    assert (tmp_path / "stages" / "double" / "sc0-000.json").exists()
    assert {k.split("/")[0] for k in rerun_tasks(before, finished_at(tmp_path))} == {"double", "total"}


def test_limit_runs_the_first_samples_and_a_full_run_completes_the_cut_unit(tmp_path: Path) -> None:
    summary = run(tmp_path, limit=3)
    assert summary.stage("double").samples_run == 3
    assert sorted(p.stem for p in (tmp_path / "stages" / "double").glob("*.json")) == ["sc0-000", "sc0-001"]
    assert list(ArtifactStore(tmp_path).read_outputs("double", "sc0-001")["doubled"]) == ["s2"]
    assert read_manifest(tmp_path / MANIFEST_FILE).num_rows == 9
    before = finished_at(tmp_path)
    summary = run(tmp_path)
    assert summary.stage("double").units_run == 5  # sc0-000 was complete; sc0-001 was cut short
    assert "double/sc0-000" not in rerun_tasks(before, finished_at(tmp_path))
    assert list(ArtifactStore(tmp_path).read_outputs("double", "sc0-001")["doubled"]) == ["s2", "s3"]


def test_quarantined_sample_is_recorded_and_skipped_downstream(tmp_path: Path) -> None:
    summary = run(tmp_path, ToyConfig(double=DoubleConfig(bad=("s3",))))
    assert not summary.ok
    assert [(q.stage, q.unit, q.sample_token, q.reason) for q in summary.quarantined] == [("double", "sc0-001", "s3", "value is cursed")]
    assert summary.stage("total").samples_skipped == 1 and summary.stage("total").samples_ok == 9
    store = ArtifactStore(tmp_path)
    assert list(store.read_outputs("total", "sc0-001")["sums"]) == ["s2"]
    assert store.read_outputs("report", "sc0-001")["summary"]["lines"] == ("s2:18.0:3",)
    rows = pq.read_table(tmp_path / MANIFEST_FILE).to_pylist()
    s3 = {r["stage"]: (r["status"], r["reason"]) for r in rows if r["sample_token"] == "s3"}
    assert s3 == {
        "double": ("quarantined", "value is cursed"),
        "total": ("skipped", "quarantined by double: value is cursed"),
        "report": ("skipped", "quarantined by double: value is cursed"),
    }
    # the quarantine is on record: a re-run with nothing to do still reports it
    again = run(tmp_path, ToyConfig(double=DoubleConfig(bad=("s3",))))
    assert all(s.units_run == 0 for s in again.stages) and len(again.quarantined) == 1


def test_superflow_error_quarantines_the_whole_unit_only(tmp_path: Path) -> None:
    run(tmp_path)  # outputs of a good earlier run must not linger once the unit fails
    summary = run(tmp_path, ToyConfig(double=DoubleConfig(fail_units=("sc1-000",))))
    assert {q.sample_token for q in summary.quarantined} == {"s5", "s6"}
    assert summary.quarantined[0].reason == "DataFileError: unit sc1-000 is unreadable"
    assert not (tmp_path / "stages" / "double" / "sc1-000.npz").exists()
    assert not (tmp_path / "stages" / "total" / "sc1-000.npz").exists()  # nothing left to compute
    assert summary.stage("report").samples_ok == 8 and summary.stage("report").samples_skipped == 2


def test_strict_stops_at_the_first_quarantine_and_leaves_it_to_retry(tmp_path: Path) -> None:
    with pytest.raises(StageError, match=r"strict run stopped: stage 'double' quarantined sample 's3'.*cursed"):
        run(tmp_path, ToyConfig(double=DoubleConfig(bad=("s3",))), strict=True)
    assert not (tmp_path / "stages" / "double" / "sc0-001.json").exists()
    run(tmp_path, ToyConfig(double=DoubleConfig(bad=("s3",))))  # records the quarantine
    with pytest.raises(StageError, match="in an earlier run.*force"):
        run(tmp_path, ToyConfig(double=DoubleConfig(bad=("s3",))), strict=True)


def test_a_crashing_stage_is_a_bug_and_keeps_finished_units(tmp_path: Path) -> None:
    with pytest.raises(StageError, match=r"(?s)'total' crashed on unit 'sc[01]-00[0-2]' with ZeroDivisionError.*bug.*Traceback"):
        run(tmp_path, ToyConfig(total=TotalConfig(crash=True)))
    before = finished_at(tmp_path)
    assert before and all(k.startswith("double/") for k in before)  # what finished is kept ...
    run(tmp_path)
    assert not rerun_tasks(before, finished_at(tmp_path)) & set(before)  # ... and not redone


def wrong_outputs(ctx: StageContext) -> dict[str, object]:
    return {"other": 1}


def test_stage_returning_undeclared_outputs_is_an_error(tmp_path: Path) -> None:
    graph = build_graph([Stage("w", 1, inputs=("dataset",), outputs=("x",), run=wrong_outputs)], external_inputs=("dataset",))
    with pytest.raises(StageError, match=r"returned outputs \['other'\], but declares \['x'\]"):
        run(tmp_path, graph=graph)


def test_missing_external_config_key_and_bad_scheduler(tmp_path: Path) -> None:
    with pytest.raises(StageError, match="not given to the run"):
        run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={}, options=RunOptions(scheduler="sync"))
    with pytest.raises(ConfigError, match="stage 'double' asks for config key 'double'"):
        run(tmp_path, config={"sleep_s": 0.0, "total": TotalConfig()})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown scheduler 'fast'"):
        run(tmp_path, scheduler="fast")


def test_manifest_with_another_schema_version_is_refused(tmp_path: Path) -> None:
    run(tmp_path, units=UNITS[:1])
    table = pq.read_table(tmp_path / MANIFEST_FILE)
    pq.write_table(table.replace_schema_metadata({"schema_id": "superflow.run-manifest", "schema_version": "0"}), tmp_path / "old.parquet")
    with pytest.raises(SchemaVersionError, match="re-run the pipeline"):
        read_manifest(tmp_path / "old.parquet")


def test_manifest_drops_stale_stages(tmp_path: Path) -> None:
    run(tmp_path)
    run(tmp_path, ToyConfig(double=DoubleConfig(factor=5.0)), stage="double")
    stages = set(pq.read_table(tmp_path / MANIFEST_FILE).column("stage").to_pylist())
    assert stages == {"double"}  # total and report were made from the old doubled values


def test_progress_bars_show_samples_per_second(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # stderr is not a terminal under pytest, so the progress comes as log lines (schemas.progress)
    with caplog.at_level("INFO", logger="superflow.progress"):
        run_pipeline(toy_graph(), UNITS[:2], config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET}, options=RunOptions(scheduler="sync"))
    assert any("double" in r.getMessage() and "sample/s" in r.getMessage() for r in caplog.records)


def test_run_options_resolve_through_the_config_layer() -> None:
    options = resolve_config(RunOptions, None, ["scheduler=tcp://10.0.0.1:8786", "stage=total", "limit=4", "force=true", "workers=1"])
    assert options == RunOptions(scheduler="tcp://10.0.0.1:8786", stage="total", limit=4, force=True, workers=1)


def test_changed_external_fingerprint_makes_everything_stale(tmp_path: Path) -> None:
    run(tmp_path)
    before = finished_at(tmp_path)
    new_dataset = ExternalInput(load=DATASET.load, salt="toy-v2")
    run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": new_dataset}, options=RunOptions(scheduler="sync", progress=False))
    assert rerun_tasks(before, finished_at(tmp_path)) == set(before)


class _Collect:
    """A dataset output that records what the engine hands it."""

    def __init__(self) -> None:
        self.calls: list[tuple[list[str], dict[str, Any], int]] = []

    def write(self, units: Any, values: Any, manifest: Any) -> None:
        self.calls.append(([u.unit_id for u in units], dict(values), len(manifest)))


def test_a_dataset_output_gets_every_units_stored_value_once_the_graph_ran(tmp_path: Path) -> None:
    collect = _Collect()
    outputs = {"counts": DatasetOutput(output="count", write=collect.write)}
    summary = run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                           dataset_outputs=outputs, options=RunOptions(scheduler="sync", progress=False))
    assert summary.dataset_outputs == ("counts",)
    (units, values, rows), = collect.calls
    assert units == [u.unit_id for u in UNITS] and values == {u.unit_id: len(u.samples) for u in UNITS}
    assert rows == 3 * sum(len(u.samples) for u in UNITS)  # one manifest row per (sample, stage)
    # A re-run that computes nothing still writes it; one stopped short of its producer does not.
    again = run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                         dataset_outputs=outputs, options=RunOptions(scheduler="sync", progress=False))
    assert again.dataset_outputs == ("counts",) and len(collect.calls) == 2
    short = run_pipeline(toy_graph(), UNITS, config=ToyConfig(total=TotalConfig(offset=1)), out_dir=tmp_path,
                         externals={"dataset": DATASET}, dataset_outputs=outputs,
                         options=RunOptions(scheduler="sync", progress=False, to_stage="double"))
    assert short.dataset_outputs == () and len(collect.calls) == 2
    with pytest.raises(StageError, match="reads 'nothing', which no stage of the graph stores"):
        run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                     dataset_outputs={"bad": DatasetOutput(output="nothing", write=collect.write)},
                     options=RunOptions(scheduler="sync", progress=False))
