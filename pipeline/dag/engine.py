"""`run_pipeline`: plan, execute on dask, summarise, write the manifest. The one entry point a CLI calls.

Example::

    graph = build_graph([decode, superpixels, project], external_inputs=("dataset",))
    units = make_units(scenes, max_samples=40)
    summary = run_pipeline(graph, units, config=cfg, out_dir=out,
                           externals={"dataset": ExternalInput(load=adapter.load_unit)},
                           options=RunOptions(stage="project", limit=8))
    sys.exit(0 if summary.ok else 1)

A run's state lives entirely in `out_dir` (sidecars next to outputs), so a killed run is resumed by
running it again. Two runs must not write to the same `out_dir` at once: hold `lock.output_lock` on it
(as `superflow.pipeline.run.preprocess.run_preprocess` does) around the call. The default "processes"
scheduler starts worker processes (forked from a server that preloads the stage modules and the main
module, `pool.py`), which import the main module: a script calling `run_pipeline` must do so under
`if __name__ == "__main__":`, and stage functions must be importable module-level functions.
Saving the resolved config beside the outputs is the caller's job (`save_resolved_config`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Optional

from superflow.pipeline.dag.executor import check_scheduler, execute_plan
from superflow.pipeline.dag.graph import StageGraph
from superflow.pipeline.dag.manifest import MANIFEST_FILE, current_sidecars, manifest_table, write_manifest
from superflow.pipeline.dag.plan import ACTION_RUN, DatasetOutput, ExternalInput, ExternalOutput, Plan, make_plan
from superflow.pipeline.dag.pool import WorkerPool, pool_modules
from superflow.pipeline.dag.release import release_inputs, release_units
from superflow.pipeline.dag.stage import STATUS_QUARANTINED
from superflow.pipeline.dag.store import ArtifactStore, Sidecar
from superflow.pipeline.dag.summary import RunSummary, summarize
from superflow.pipeline.dag.task import TaskReport
from superflow.pipeline.dag.timing import run_timing
from superflow.pipeline.dag.units import WorkUnit, limit_units
from superflow.pipeline.base.errors import StageError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunOptions:
    """How to run (never what to compute: that is the config, and it is what fingerprints cover).

    Optional[...] rather than `X | None` so the config layer can embed this class on Python 3.10 too.
    """

    scheduler: str = "processes"  # processes | threads | sync | tcp://HOST:PORT
    workers: int = 2  # local worker processes or threads (ignored for a distributed scheduler)
    stage: Optional[str] = None  # only this stage (plus what it needs that is missing or stale)
    from_stage: Optional[str] = None  # this stage and everything downstream of it
    to_stage: Optional[str] = None  # this stage and everything upstream of it
    limit: Optional[int] = None  # only the first N samples, in unit order
    force: bool = False  # recompute the selected stages even where up to date
    strict: bool = False  # stop at the first quarantined sample instead of recording it
    progress: bool = True  # a tqdm bar per stage
    compress: bool = True  # Blosc-compress stored outputs (False: raw .npy members, memory-mapped when read)
    keep_intermediates: bool = False  # keep the graph's intermediates instead of releasing them once consumed


def run_pipeline(
    graph: StageGraph,
    units: Sequence[WorkUnit],
    *,
    config: Any,
    out_dir: str | Path,
    externals: Mapping[str, ExternalInput] | None = None,
    sinks: Mapping[str, ExternalOutput] | None = None,
    dataset_outputs: Mapping[str, DatasetOutput] | None = None,
    preload: Sequence[str] = (),
    options: RunOptions = RunOptions(),
    report_manifest: str | Path | None = None,
) -> RunSummary:
    """Bring the selected stages up to date for `units` under `out_dir`, and summarise the result.

    `config` is the resolved run config (a dataclass or a mapping); each stage sees the values at its
    `config_keys`. `sinks` write the graph's external outputs per unit and `dataset_outputs` the run's
    dataset-level outputs once the graph has run (see `plan.ExternalOutput`, `plan.DatasetOutput`);
    `preload` names modules the worker processes import before their first task (what the stages
    import lazily). Raises StageError for a malformed selection, a crashing stage, or (with
    `options.strict`) any quarantine; ConfigError for a missing config key or a bad option.
    Quarantined samples do not raise: they are in the returned summary and in `manifest.parquet`.
    `report_manifest` is the manifest the summary and the warning point people to (default: the
    engine's own, `out_dir/manifest.parquet`), for a caller that publishes its own merged manifest.
    """
    started = time.time()
    externals, sinks, dataset_outputs = dict(externals or {}), dict(sinks or {}), dict(dataset_outputs or {})
    _check_run(graph, sinks, dataset_outputs, options)
    store = ArtifactStore(Path(out_dir), compress=options.compress, types=graph.stored_types)
    units = limit_units(units, options.limit)
    selection = graph.select(stage=options.stage, from_stage=options.from_stage, to_stage=options.to_stage)
    # The worker processes start now and import the stage modules while the driver plans.
    modules = (*pool_modules((graph.stage(n) for n in selection.needed), externals), *preload)
    pool = WorkerPool(modules) if options.scheduler == "processes" else None
    if pool is not None:
        pool.start()
    plan = make_plan(graph, units, config=config, store=store, externals=externals, selection=selection,
                     force=options.force, sinks=sinks)
    planned = time.time()
    if options.strict:
        _refuse_recorded_quarantines(plan)
    for name in selection.needed:
        store.remove_temporaries(name)
    on_done, keep = _releaser(plan, store, sinks, options)
    reports = execute_plan(plan, store=store, externals=externals, scheduler=options.scheduler, workers=options.workers,
                           strict=options.strict, progress=options.progress, sinks=sinks, pool=pool, on_done=on_done)
    if on_done is not None:  # what earlier runs kept, and what a stopped-short run left, once consumed
        release_units(graph, store, sinks, units, keep=keep)
    sidecars = _selection_sidecars(plan, store)
    table = manifest_table(current_sidecars(store, graph.names, units, plan.fingerprints, known=sidecars))
    write_manifest(table, store.root / MANIFEST_FILE)
    written = _write_dataset_outputs(plan, store, dataset_outputs, table.to_pylist())
    finished = time.time()
    timing = run_timing(started_at=started, planned_at=planned, pool_ready_at=pool.ready_at if pool else None,
                        reports=reports, finished_at=finished)
    summary = replace(summarize(plan, reports, sidecars, wall_s=finished - started, timing=timing),
                      manifest=str(report_manifest or store.root / MANIFEST_FILE), dataset_outputs=written)
    logger.debug("run finished\n%s", summary.format())  # the CLI prints the summary
    if not summary.ok:
        logger.warning("%d sample(s) quarantined; reasons in %s", len(summary.quarantined_samples), summary.manifest)
    return summary


def _releaser(plan: Plan, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], options: RunOptions
              ) -> tuple[Callable[[TaskReport], None] | None, frozenset[str]]:
    """What releases consumed intermediates after each task (None with `keep_intermediates`), and the
    stages it leaves alone: those a `--stage` run asked for, whose output is what the user wants."""
    if options.keep_intermediates or not plan.graph.intermediates:
        return None, frozenset()
    keep = plan.selection.targets if options.stage is not None else frozenset()
    units = {u.unit_id: u for u in plan.units}
    pending = {(t.stage, t.unit.unit_id) for t in plan.to_run()}  # their sidecars are an earlier run's

    def on_done(report: TaskReport) -> None:
        pending.discard((report.stage, report.unit))
        release_inputs(plan.graph, store, sinks, report.stage, units[report.unit], keep=keep, pending=pending)

    return on_done, keep


def _check_run(graph: StageGraph, sinks: Mapping[str, ExternalOutput], dataset_outputs: Mapping[str, DatasetOutput],
               options: RunOptions) -> None:
    """Refuse, before any work, a run whose options or outputs do not fit the graph."""
    check_scheduler(options.scheduler)
    missing = sorted(graph.external_outputs - set(sinks))
    if missing:
        raise StageError(f"external outputs {missing} are declared in the graph but no sink is given to the run")
    for name, output in dataset_outputs.items():
        if output.output not in graph.producers or output.output in graph.external_outputs:
            raise StageError(f"dataset output {name!r} reads {output.output!r}, which no stage of the graph stores")
        if output.output in graph.intermediates:
            raise StageError(f"dataset output {name!r} reads {output.output!r}, which the graph declares an "
                             "intermediate (deleted once consumed); take it out of the intermediates")


def _write_dataset_outputs(plan: Plan, store: ArtifactStore, dataset_outputs: Mapping[str, DatasetOutput],
                           manifest: Sequence[Mapping[str, Any]]) -> tuple[str, ...]:
    """Write every dataset output whose producing stage is current for every unit; their names."""
    written = []
    for name, output in dataset_outputs.items():
        producer = plan.graph.producers[output.output]
        values: dict[str, Any] = {}
        for unit in plan.units:
            sidecar = store.done(producer, unit.unit_id, plan.fingerprints[(producer, unit.unit_id)])
            if sidecar is None:
                logger.info("stage %s is not current for unit %s: %s not written", producer, unit.unit_id, name)
                break
            values[unit.unit_id] = (store.read_outputs(producer, unit.unit_id, [output.output])[output.output]
                                    if sidecar.has_data else None)
        else:
            output.write(plan.units, values, manifest)
            written.append(name)
    return tuple(written)


def _selection_sidecars(plan: Plan, store: ArtifactStore) -> dict[tuple[str, str], Sidecar]:
    sidecars: dict[tuple[str, str], Sidecar] = {}
    for task in plan.tasks:
        sidecar = store.read_sidecar(task.stage, task.unit.unit_id) if task.action == ACTION_RUN else task.sidecar
        if sidecar is None or sidecar.fingerprint != task.fingerprint:
            raise StageError(f"{task.stage}/{task.unit.unit_id} should be up to date after the run but is not; is another run writing to {store.root}?")
        sidecars[(task.stage, task.unit.unit_id)] = sidecar
    return sidecars


def _refuse_recorded_quarantines(plan: Plan) -> None:
    """A strict run stops at the first quarantine, including one recorded by an earlier run."""
    for task in plan.tasks:
        if task.sidecar is None:
            continue
        for token, state in task.sidecar.samples.items():
            if state.status == STATUS_QUARANTINED:
                raise StageError(
                    f"strict run stopped: stage {task.stage!r} quarantined sample {token!r} of unit {task.unit.unit_id!r} "
                    f"in an earlier run: {state.reason}; repair that input and re-run (a repaired input is "
                    f"picked up without --force)"
                )
