"""An external input marked `stops_run` (a model file) stops the run with its load error, in one
StageError naming the stage and the input, instead of quarantining every unit; once the input loads
again, the same run goes through (issue 20.3)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from superflow.pipeline.base.errors import ModelContractError, StageError
from superflow.pipeline.dag import ExternalInput, RunOptions, RunSummary, run_pipeline
from tests.pipeline.dag.dag_toy_stages import DATASET, ToyConfig, load_dataset, toy_graph, toy_units

UNITS = toy_units()


def broken_model(unit: object) -> dict:
    raise ModelContractError("model /m/vfm.onnx: std [0.0, 0.3, 0.3] must lie in [1/255, 1]; re-export it")


def _run(out: Path, dataset: ExternalInput, scheduler: str = "sync") -> RunSummary:
    return run_pipeline(toy_graph(), UNITS, config=ToyConfig(), out_dir=out, externals={"dataset": dataset},
                        options=RunOptions(scheduler=scheduler, progress=False))


def test_a_load_error_quarantines_the_unit_unless_the_input_stops_the_run(tmp_path: Path) -> None:
    quarantining = _run(tmp_path / "a", ExternalInput(load=broken_model, salt="toy-v1"))
    assert {q.sample_token for q in quarantining.quarantined} == {t for u in UNITS for t in u.samples}

    out = tmp_path / "b"
    stopping = ExternalInput(load=broken_model, salt="toy-v1", stops_run=True)
    with pytest.raises(StageError) as caught:
        _run(out, stopping)
    message = str(caught.value)
    assert message.startswith("stage 'double' cannot run: its input 'dataset' is unusable: ModelContractError: "
                              "model /m/vfm.onnx: std [0.0, 0.3, 0.3]") and "\n" not in message
    assert not list((out / "stages").glob("*/*.json"))  # no unit recorded as done or quarantined
    repaired = _run(out, dataclasses.replace(stopping, load=load_dataset))
    assert repaired.ok and not repaired.quarantined
    assert repaired.stage("report").samples_ok == sum(len(u.samples) for u in UNITS)
    assert _run(out, DATASET).stage("double").units_run == 0  # same salt: up to date


def test_the_run_stops_on_a_process_pool_too(tmp_path: Path) -> None:
    stopping = ExternalInput(load=broken_model, salt="toy-v1", stops_run=True)
    with pytest.raises(StageError, match=r"^stage 'double' cannot run: its input 'dataset' is unusable"):
        _run(tmp_path, stopping, scheduler="processes")
