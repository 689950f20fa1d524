"""The plan: for every selected (stage, unit), its fingerprint and whether it must run.

Planning reads only sidecars, never data, and decides everything before a task is submitted, so the
dask graph holds exactly the work to do. Fingerprints are computed for every stage of the graph (not
only the selected ones) so that the manifest can tell current outputs from stale ones.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.dag.fingerprint import canonical, config_slice, stage_fingerprint, unit_fingerprint
from superflow.pipeline.dag.graph import Selection, StageGraph
from superflow.pipeline.dag.store import ArtifactStore, Sidecar
from superflow.pipeline.dag.units import WorkUnit
from superflow.pipeline.base.errors import StageError

logger = logging.getLogger(__name__)

ACTION_RUN = "run"
ACTION_DONE = "done"  # up to date on disk


@dataclass(frozen=True)
class ExternalInput:
    """An input that no stage produces (for example "dataset"), loaded per unit on the worker.

    `load(unit)` returns the value a stage sees in `ctx.inputs`; it may raise a SuperFlowError (such as
    DataFileError), which quarantines the unit. With `per_sample`, the stage sees `load` bound to the
    unit instead, and calls it per sample (`inputs[name](token)`): a large input (a sample's images) is
    then read when it is needed and dropped after, and a SuperFlowError quarantines only that sample. `fingerprint(unit)` must change whenever what `load`
    returns would; the default hashes the unit's sample tokens and `salt` (say, the dataset version).
    Both callables travel to worker processes, so they must be picklable (module-level functions or
    bound methods of picklable objects). With `stops_run` (a per-unit input only), a SuperFlowError from
    `load` stops the run as one StageError instead of quarantining the unit: for an input that is not a
    sample's data but the same for every unit, such as a model file, which no sample can be blamed for.
    """

    load: Callable[..., Any]
    fingerprint: Callable[[WorkUnit], str] | None = None
    salt: str = ""
    per_sample: bool = False  # load(unit, token) -> the sample's value, called once per sample on demand
    stops_run: bool = False  # a load error stops the run (a model file), rather than quarantine the unit

    def fingerprint_of(self, unit: WorkUnit) -> str:
        return self.fingerprint(unit) if self.fingerprint is not None else unit_fingerprint(unit, self.salt)


@dataclass(frozen=True)
class ExternalOutput:
    """An output that leaves the engine's store (for example the training shard): `write(unit, value)`
    puts it in its final place. The stage declares it in its outputs like any other; the engine hands
    the value to `write` instead of storing it (a None value is not handed on: nothing to write).
    `write` must be atomic and picklable, as `load` is.

    `write` returns a record of what it wrote (JSON: say, the path and a digest of the written
    metadata), which the engine keeps in the task's sidecar beside its fingerprint. With `present`,
    the task is up to date only while `present(unit, record)` says that very output is still in
    place: a deleted or replaced one is written again by a plain re-run.
    """

    write: Callable[[WorkUnit, Any], Any]
    present: Callable[[WorkUnit, Any], bool] | None = None


@dataclass(frozen=True)
class DatasetOutput:
    """An output of the whole run rather than of one unit (for example one table of every unit's rows).

    Once the graph has run, the engine calls `write(units, values, manifest)`: the run's units, `values`
    (unit id -> that unit's stored value of the stage output `output`, None where the unit stored none
    because every one of its samples was quarantined upstream) and the engine's manifest rows (one dict
    per (sample, stage)). It does so only when the producing stage is current for every unit (a run
    stopped short of it writes nothing; `RunSummary.dataset_outputs` says what was written). `output`
    stays a stored output, so a re-run that computes nothing can still write it.
    """

    output: str
    write: Callable[[Sequence[WorkUnit], Mapping[str, Any], Sequence[Mapping[str, Any]]], None]


@dataclass(frozen=True)
class PlannedTask:
    """One (stage, unit): its fingerprint, its inputs' fingerprints and what the run does with it."""

    stage: str
    unit: WorkUnit
    fingerprint: str
    input_fingerprints: Mapping[str, str]
    action: str
    sidecar: Sidecar | None = None  # the up-to-date sidecar when action is "done"


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything a run will do, in run order (stage by stage, units in the order given)."""

    graph: StageGraph
    selection: Selection
    units: tuple[WorkUnit, ...]
    tasks: tuple[PlannedTask, ...]  # the selection's needed stages x units
    fingerprints: Mapping[tuple[str, str], str]  # (stage, unit id) -> fingerprint, for every stage
    config_slices: Mapping[str, dict[str, Any]]  # stage -> its config slice

    def to_run(self) -> tuple[PlannedTask, ...]:
        return tuple(t for t in self.tasks if t.action == ACTION_RUN)


def make_plan(
    graph: StageGraph,
    units: Sequence[WorkUnit],
    *,
    config: Any,
    store: ArtifactStore,
    externals: Mapping[str, ExternalInput],
    selection: Selection,
    force: bool = False,
    sinks: Mapping[str, ExternalOutput] | None = None,
) -> Plan:
    """Fingerprint every (stage, unit) and decide which of the selected ones must run.

    A target runs when forced, or when it is not up to date: its sidecar is missing or has another
    fingerprint, its stored data file is gone or not the one the sidecar describes, or an output a
    sink wrote for it is no longer in place (`sinks`: `ExternalOutput.present`). A stage upstream of
    the targets runs only when it is not up to date and a task that runs reads it. A released stage
    output (an intermediate deleted once consumed, `release.py`) counts as up to date until a task
    that runs reads it: then it is recomputed.
    """
    missing = sorted(graph.external_inputs - set(externals))
    if missing:
        raise StageError(f"external inputs {missing} are declared in the graph but not given to the run")
    if len({u.unit_id for u in units}) != len(units):
        raise StageError("two work units share an id; build units with make_units, which keeps ids unique")
    slices = {s.name: config_slice(config, s.config_keys, stage=s.name) for s in graph.stages}
    fingerprints, inputs_of = _fingerprints(graph, units, slices, externals)
    actions: dict[tuple[str, str], tuple[str, Sidecar | None]] = {}
    for name in reversed(selection.needed):
        consumers = [c for c in graph.downstream(name) if c in selection.needed]
        for unit in units:
            key = (name, unit.unit_id)
            if name in selection.targets and force:
                actions[key] = (ACTION_RUN, None)
                continue
            sidecar = store.done(name, unit.unit_id, fingerprints[key])
            if sidecar is not None and not sinks_in_place(graph, name, unit, sidecar, sinks or {}):
                sidecar = None
            running = [c for c in consumers if actions[(c, unit.unit_id)][0] == ACTION_RUN]
            if sidecar is not None and any(set(sidecar.released) & set(graph.stage(c).inputs) for c in running):
                sidecar = None  # up to date, but a task that runs reads an output of it that was released
            wanted = name in selection.targets or bool(running)
            actions[key] = (ACTION_DONE, sidecar) if sidecar is not None or not wanted else (ACTION_RUN, None)
    tasks = []
    for name in selection.needed:
        for unit in units:
            key = (name, unit.unit_id)
            action, sidecar = actions[key]
            if action == ACTION_DONE and sidecar is None:
                continue  # stale, but nothing selected needs it: neither run nor report it
            tasks.append(PlannedTask(name, unit, fingerprints[key], inputs_of[key], action, sidecar))
    plan = Plan(graph, selection, tuple(units), tuple(tasks), fingerprints, slices)
    logger.info("plan: %d of %d selected (stage, unit) tasks to run", len(plan.to_run()), len(tasks))
    return plan


def sinks_in_place(graph: StageGraph, stage: str, unit: WorkUnit, sidecar: Sidecar,
                   sinks: Mapping[str, ExternalOutput], *, log: bool = True) -> bool:
    """Whether every output the stage's sinks wrote for `unit` (recorded in its sidecar) is still there
    (`log`: say so when one is not, as the plan does before writing it again)."""
    names = [n for n in graph.stage(stage).outputs if n in graph.external_outputs and sinks.get(n) is not None]
    if not names:
        return True
    if sidecar.sinks is None:  # written before sinks were recorded: nothing to check the output against
        if log:
            logger.info("%s/%s: no record of its written outputs; writing them again", stage, unit.unit_id)
        return False
    for name in names:
        record, check = sidecar.sinks.get(name), sinks[name].present
        if record is not None and check is not None and not check(unit, record):
            if log:
                logger.warning("%s/%s: its output %r is missing or was replaced since it was written; "
                               "writing it again", stage, unit.unit_id, name)
            return False
    return True


def _fingerprints(
    graph: StageGraph, units: Sequence[WorkUnit], slices: Mapping[str, dict[str, Any]], externals: Mapping[str, ExternalInput]
) -> tuple[dict[tuple[str, str], str], dict[tuple[str, str], dict[str, str]]]:
    fingerprints: dict[tuple[str, str], str] = {}
    inputs_of: dict[tuple[str, str], dict[str, str]] = {}
    for unit in units:
        external_fps = {name: externals[name].fingerprint_of(unit) for name in graph.external_inputs}
        for stage in graph.stages:
            key = (stage.name, unit.unit_id)
            inputs = {
                name: external_fps[name] if name in external_fps else fingerprints[(graph.producers[name], unit.unit_id)]
                for name in stage.inputs
            }
            inputs_of[key] = inputs
            fingerprints[key] = stage_fingerprint(
                name=stage.name, version=stage.version, config_slice=canonical(slices[stage.name]), input_fingerprints=inputs, unit=unit
            )
    return fingerprints, inputs_of

