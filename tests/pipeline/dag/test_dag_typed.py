"""Typed stage cores through the engine: parameters name inputs, settings come typed from config keys,
outputs are dataclasses stored field by field, a data error quarantines one sample."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.dag import (
    ArtifactStore,
    ExternalInput,
    ExternalOutput,
    RunOptions,
    build_graph,
    make_units,
    run_pipeline,
    sample_stage,
    unit_stage,
)
from superflow.pipeline.dag.codec import TreeError, decode_tree, encode_tree
from superflow.pipeline.base.errors import StageError
from tests.pipeline.dag import typed_toy_stages as toy


@dataclass(frozen=True)
class ScaleSection:
    factor: float = 2.0
    bad: tuple[str, ...] = ()


@dataclass(frozen=True)
class ToyConfig:
    scale: ScaleSection = field(default_factory=ScaleSection)


SCALE = sample_stage("scale", 1, toy.scale, outputs=("scaled", "sums"), config_keys=("scale.factor", "scale.bad"),
                     unit_inputs=("offset",))
TOTAL = unit_stage("total", 1, toy.total, outputs=("total",))
EXTERNALS = {"value": ExternalInput(load=toy.load_value, per_sample=True, salt="v1"),
             "offset": ExternalInput(load=toy.load_offset, salt="o1")}


def _run(tmp_path: Path, tokens: list[str], config: ToyConfig = ToyConfig()):  # type: ignore[no-untyped-def]
    graph = build_graph([TOTAL, SCALE], external_inputs=("value", "offset"), stored_types=(toy.Scaled,))
    units = make_units([("sc", tokens)], max_samples=10)
    summary = run_pipeline(graph, units, config=config, out_dir=tmp_path, externals=EXTERNALS,
                           options=RunOptions(scheduler="sync", progress=False))
    return summary, ArtifactStore(tmp_path, types=(toy.Scaled,)), units[0].unit_id


def test_typed_stages_compute_store_and_quarantine(tmp_path: Path) -> None:
    assert SCALE.inputs == ("value", "offset") and TOTAL.inputs == ("scaled", "value")
    summary, store, unit = _run(tmp_path, ["s1", "s2x", "s4"], ToyConfig(ScaleSection(factor=3.0, bad=("4",))))
    scaled = store.read_outputs("scale", unit)
    assert sorted(scaled["scaled"]) == ["s1"]  # s2x: its loader failed; s4: the core raised
    got = scaled["scaled"]["s1"]
    assert isinstance(got, toy.Scaled) and got.label == "x3.0"
    np.testing.assert_array_equal(got.values, np.array([3, 6, 9], np.float32))
    assert scaled["sums"]["s1"] == 1 + 2 + 3 + 100.0  # the unit input reached every sample
    reasons = {q.sample_token: q.reason for q in summary.quarantined}
    assert set(reasons) == {"s2x", "s4"}
    assert "scale: " in str(reasons["s2x"]) and "unreadable" in str(reasons["s2x"])
    assert "cursed value" in str(reasons["s4"])
    assert store.read_outputs("total", unit)["total"] == {"samples": ["s1"], "sum": 18.0, "raw": 6.0}


def test_a_config_change_reruns_the_stage_that_reads_it(tmp_path: Path) -> None:
    _run(tmp_path, ["s1", "s3"])
    again, _, _ = _run(tmp_path, ["s1", "s3"])
    assert {s.stage: s.units_run for s in again.stages} == {"scale": 0, "total": 0}
    changed, store, unit = _run(tmp_path, ["s1", "s3"], ToyConfig(ScaleSection(factor=5.0)))
    assert {s.stage: s.units_run for s in changed.stages} == {"scale": 1, "total": 1}
    assert store.read_outputs("total", unit)["total"]["sum"] == 5.0 * (6 + 12)


def test_declaration_mistakes_are_refused() -> None:
    with pytest.raises(StageError, match="declares no config_keys"):
        sample_stage("x", 1, toy.needs_settings_without_keys, outputs=("y",))
    with pytest.raises(StageError, match="takes `samples`"):
        unit_stage("x", 1, toy.scale, outputs=("y", "z"), config_keys=("scale.factor",))


def test_outputs_leaving_the_store_go_to_their_sink(tmp_path: Path) -> None:
    written: list[object] = []
    graph = build_graph([SCALE, TOTAL], external_inputs=("value", "offset"), external_outputs=("total",),
                        stored_types=(toy.Scaled,))
    with pytest.raises(StageError, match="no sink"):
        run_pipeline(graph, make_units([("sc", ["s1"])]), config=ToyConfig(), out_dir=tmp_path, externals=EXTERNALS,
                     options=RunOptions(scheduler="sync", progress=False))
    sinks = {"total": ExternalOutput(write=lambda unit, value: written.append((unit.unit_id, value)))}
    run_pipeline(graph, make_units([("sc", ["s1"])]), config=ToyConfig(), out_dir=tmp_path, externals=EXTERNALS,
                 sinks=sinks, options=RunOptions(scheduler="sync", progress=False))
    assert written == [("sc-000", {"samples": ["s1"], "sum": 12.0, "raw": 6.0})]
    with pytest.raises(StageError, match="leave the store"):
        build_graph([SCALE, TOTAL], external_inputs=("value", "offset"), external_outputs=("scaled",))


def test_dataclasses_round_trip_field_by_field_and_foreign_types_are_refused() -> None:
    value = {"a": [toy.Scaled(np.arange(3.0), "l"), None]}
    skeleton, arrays = encode_tree(value, (toy.Scaled,))
    back = decode_tree(skeleton, arrays, (toy.Scaled,))
    assert isinstance(back["a"][0], toy.Scaled) and back["a"][0].label == "l" and back["a"][1] is None
    with pytest.raises(TreeError, match="not one of the 0 stage-output types"):
        decode_tree(skeleton, arrays)  # a type outside the reader's list, though it is imported
    with pytest.raises(StageError, match="not among the graph's stored types"):
        encode_tree(value)  # nor is one written that the graph does not list
    for foreign in (b"antigravity:Scaled", b"os.path:join", b"torch:_dynamo.X", b"superflow.nope:X"):
        before = set(sys.modules)
        with pytest.raises(TreeError, match="not one of the 1 stage-output types"):
            decode_tree(skeleton.replace(b"tests.pipeline.dag.typed_toy_stages:Scaled", foreign), arrays, (toy.Scaled,))
        assert set(sys.modules) == before, foreign  # looked up in the list: nothing imported
