"""build_graph orders and checks stages; StageGraph.select cuts the graph like the CLI options do."""

from __future__ import annotations

import pytest

from superflow.pipeline.dag import Stage, StageContext, build_graph, chunk_scene, limit_units, make_units
from superflow.pipeline.base.errors import StageError


def noop(ctx: StageContext) -> dict[str, object]:
    return {}


def stage(name: str, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> Stage:
    return Stage(name, 1, inputs=inputs, outputs=outputs, run=noop)


# a -> b -> d, a -> c -> d, e independent
A = stage("a", ("dataset",), ("x",))
B = stage("b", ("x",), ("y",))
C = stage("c", ("x",), ("z",))
D = stage("d", ("y", "z"), ("w",))
E = stage("e", ("dataset",), ("v",))


def graph():  # type: ignore[no-untyped-def]
    return build_graph([D, C, E, B, A], external_inputs=("dataset",))


def test_stages_are_ordered_by_their_inputs_with_ties_in_listed_order() -> None:
    assert graph().names == ("e", "a", "c", "b", "d")
    assert build_graph([A, B, C, D, E], external_inputs=("dataset",)).names == ("a", "b", "c", "d", "e")


def test_upstream_downstream_and_closures() -> None:
    g = graph()
    assert g.upstream("d") == ("c", "b")
    assert g.downstream("a") == ("c", "b")
    assert g.ancestors("d") == {"a", "b", "c"}
    assert g.descendants("a") == {"b", "c", "d"}
    assert g.producers["y"] == "b"


def test_cycle_is_reported_as_a_path() -> None:
    with pytest.raises(StageError, match=r"cycle: (p -> q -> p|q -> p -> q)"):
        build_graph([stage("p", ("m",), ("n",)), stage("q", ("n",), ("m",))])


def test_self_loop_is_a_cycle() -> None:
    with pytest.raises(StageError, match="cycle"):
        build_graph([stage("p", ("m",), ("m",))])


def test_duplicate_output_names_both_producers() -> None:
    with pytest.raises(StageError, match=r"'x' is output by both 'a' and 'a2'"):
        build_graph([A, stage("a2", ("dataset",), ("x",))], external_inputs=("dataset",))


def test_duplicate_stage_name() -> None:
    with pytest.raises(StageError, match="two stages are called 'a'"):
        build_graph([A, stage("a", ("dataset",), ("q",))], external_inputs=("dataset",))


def test_unknown_input_lists_known_artifacts() -> None:
    with pytest.raises(StageError, match=r"reads 'dataset', which no stage outputs.*known artifacts: x"):
        build_graph([A, B])


def test_output_may_not_shadow_an_external_input() -> None:
    with pytest.raises(StageError, match="also declared an external input"):
        build_graph([stage("a", (), ("dataset",))], external_inputs=("dataset",))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"name": "bad name"}, "stage name"),
        ({"name": "../up"}, "stage name"),
        ({"version": -1}, "version"),
        ({"version": True}, "version"),
        ({"inputs": "dataset"}, "tuple of str"),
        ({"outputs": ("x", "x")}, "twice"),
        ({"outputs": ("a/b",)}, "must match"),
        ({"run": 3}, "callable"),
    ],
)
def test_stage_declaration_is_validated(kwargs: dict[str, object], message: str) -> None:
    fields: dict[str, object] = {"name": "s", "version": 0, "inputs": (), "outputs": ("x",), "run": noop}
    fields.update(kwargs)
    with pytest.raises(StageError, match=message):
        Stage(**fields)  # type: ignore[arg-type]


def test_select_everything_by_default() -> None:
    sel = graph().select()
    assert sel.targets == {"a", "b", "c", "d", "e"}
    assert sel.needed == ("e", "a", "c", "b", "d")


def test_select_stage_needs_its_ancestors_only() -> None:
    sel = graph().select(stage="b")
    assert sel.targets == {"b"}
    assert sel.needed == ("a", "b")


def test_select_from_and_to() -> None:
    g = graph()
    assert g.select(from_stage="c").targets == {"c", "d"}
    assert g.select(from_stage="c").needed == ("a", "c", "b", "d")  # b is needed by d, not a target
    assert g.select(to_stage="b").targets == {"a", "b"}
    assert g.select(from_stage="b", to_stage="d").targets == {"b", "d"}


def test_select_errors() -> None:
    g = graph()
    with pytest.raises(StageError, match=r"unknown stage 'zz'; known stages: e, a, c, b, d"):
        g.select(stage="zz")
    with pytest.raises(StageError, match="cannot be combined"):
        g.select(stage="a", to_stage="d")
    with pytest.raises(StageError, match="does not depend on"):
        g.select(from_stage="e", to_stage="d")


def test_chunk_scene_ids_and_sizes() -> None:
    units = chunk_scene("scene-0061", [f"t{i}" for i in range(5)], max_samples=2)
    assert [u.unit_id for u in units] == ["scene-0061-000", "scene-0061-001", "scene-0061-002"]
    assert [u.samples for u in units] == [("t0", "t1"), ("t2", "t3"), ("t4",)]
    assert all(u.scene == "scene-0061" for u in units)


def test_make_units_rejects_repeats() -> None:
    with pytest.raises(StageError, match="listed twice"):
        make_units([("s", ["a"]), ("s", ["b"])])
    with pytest.raises(StageError, match="more than one scene"):
        make_units([("s", ["a"]), ("t", ["a"])])
    with pytest.raises(StageError, match="must match"):
        make_units([("bad/scene", ["a"])])


def test_limit_units_keeps_the_first_samples() -> None:
    units = make_units([("s", ["a", "b", "c"]), ("t", ["d", "e"])], max_samples=2)
    limited = limit_units(units, 3)
    assert [(u.unit_id, u.samples) for u in limited] == [("s-000", ("a", "b")), ("s-001", ("c",))]
    assert limit_units(units, None) == units
    assert limit_units(units, 100) == units
    with pytest.raises(StageError, match=">= 1"):
        limit_units(units, 0)
