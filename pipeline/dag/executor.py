"""Runs a plan's tasks on dask: one delayed task per (stage, unit), depending on the upstream
(stage, unit) tasks that also run.

Schedulers: "processes" (default: a local pool of worker processes, each limited to one BLAS/OpenMP
thread so that `workers` processes use `workers` cores; forked from a preloaded forkserver, see
`pool.py`), "threads", "sync" (one thread, in order:
for debugging and tests), or the address of a running dask distributed scheduler ("tcp://HOST:PORT"),
which gets the same graph. Tasks return `TaskReport`s; outputs go to disk, never through dask.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import dask
from dask.callbacks import Callback

from superflow.pipeline.dag.fingerprint import canonical
from superflow.pipeline.dag.plan import ExternalInput, ExternalOutput, Plan, PlannedTask
from superflow.pipeline.dag.pool import WorkerPool
from superflow.pipeline.dag.store import ArtifactStore
from superflow.pipeline.dag.task import TaskReport, TaskSpec, execute_task
from superflow.pipeline.base.errors import StageError
from superflow.schemas.errors import ConfigError
from superflow.schemas.progress import progress_bar

logger = logging.getLogger(__name__)

LOCAL_SCHEDULERS = {"processes": "processes", "threads": "threads", "sync": "synchronous"}
REMOTE_PREFIXES = ("tcp://", "tls://", "inproc://", "ws://", "wss://")


def check_scheduler(scheduler: str) -> None:
    """ConfigError unless `scheduler` is a local scheduler name or a distributed scheduler address."""
    if scheduler not in LOCAL_SCHEDULERS and not scheduler.startswith(REMOTE_PREFIXES):
        raise ConfigError(f"unknown scheduler {scheduler!r}; use one of {', '.join(LOCAL_SCHEDULERS)} or a dask scheduler address such as tcp://HOST:8786")


def execute_plan(
    plan: Plan,
    *,
    store: ArtifactStore,
    externals: Mapping[str, ExternalInput],
    scheduler: str = "processes",
    workers: int = 2,
    strict: bool = False,
    progress: bool = True,
    sinks: Mapping[str, ExternalOutput] | None = None,
    pool: WorkerPool | None = None,
    on_done: Callable[[TaskReport], None] | None = None,
) -> list[TaskReport]:
    """Run every task of `plan` whose action is "run"; returns their reports in completion order.

    `pool` is the process pool for the "processes" scheduler, started by the caller so that its
    workers import while the driver plans (one is made here otherwise); it gets at most
    min(workers, tasks) processes, and is closed when this returns. `on_done` is called on the driver
    with each finished task's report, as it finishes (the engine releases consumed intermediates there).

    Raises StageError from the first failing task (a crash, or any quarantine when `strict`); tasks
    already finished keep their outputs and sidecars.
    """
    check_scheduler(scheduler)
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    to_run = plan.to_run()
    if not to_run:
        return []
    in_process = scheduler in ("threads", "sync")
    delayeds = _dask_graph(plan, to_run, store=store, externals=externals, strict=strict, single_thread=not in_process,
                           sinks=dict(sinks or {}))
    bars = _Progress(to_run, enabled=progress, on_done=on_done)
    try:
        if scheduler == "processes":
            pool = pool or WorkerPool(())
            try:
                return _run_local(delayeds, "processes", workers, bars, executor=pool.open(min(workers, len(to_run))))
            finally:
                pool.close()
        if scheduler in LOCAL_SCHEDULERS:
            return _run_local(delayeds, LOCAL_SCHEDULERS[scheduler], workers, bars)
        return _run_distributed(delayeds, scheduler, bars)
    finally:
        bars.close()


def _dask_graph(
    plan: Plan,
    to_run: Sequence[PlannedTask],
    *,
    store: ArtifactStore,
    externals: Mapping[str, ExternalInput],
    strict: bool,
    single_thread: bool,
    sinks: Mapping[str, ExternalOutput],
) -> list[Any]:
    graph = plan.graph
    nodes: dict[tuple[str, str], Any] = {}
    run_fn = dask.delayed(execute_task, pure=False, traverse=False)
    for task in to_run:  # the plan lists stages in run order, so upstream nodes exist already
        stage = graph.stage(task.stage)
        upstream = graph.upstream(task.stage)
        spec = TaskSpec(
            stage=stage,
            unit=task.unit,
            fingerprint=task.fingerprint,
            input_fingerprints=task.input_fingerprints,
            producers={up: plan.fingerprints[(up, task.unit.unit_id)] for up in upstream},
            artifact_producers={name: graph.producers[name] for name in stage.inputs if name in graph.producers},
            externals={name: externals[name] for name in stage.inputs if name in graph.external_inputs},
            config=plan.config_slices[task.stage],
            config_canonical=canonical(plan.config_slices[task.stage]),
            store=store,
            strict=strict,
            single_thread=single_thread,
            sinks={name: sinks[name] for name in stage.outputs if name in graph.external_outputs},
        )
        deps = [nodes[(up, task.unit.unit_id)] for up in upstream if (up, task.unit.unit_id) in nodes]
        nodes[(task.stage, task.unit.unit_id)] = run_fn(spec, *deps, dask_key_name=f"{task.stage}/{task.unit.unit_id}")
    return list(nodes.values())


def _run_local(delayeds: list[Any], scheduler: str, workers: int, bars: _Progress, executor: Any = None) -> list[TaskReport]:
    reports: list[TaskReport] = []

    def posttask(key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
        if isinstance(result, TaskReport):
            reports.append(result)
            bars.update(result)

    # chunksize=1: tasks are coarse (a whole unit), so batching them would only starve workers.
    # With `executor` (the process pool) dask takes its size from it and leaves closing it to us.
    extra = {"pool": executor} if executor is not None else {"num_workers": workers}
    with Callback(posttask=posttask):
        dask.compute(*delayeds, scheduler=scheduler, optimize_graph=False, chunksize=1, **extra)
    return reports


def _run_distributed(delayeds: list[Any], address: str, bars: _Progress) -> list[TaskReport]:
    from distributed import Client, as_completed

    try:
        client = Client(address, set_as_default=False, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise StageError(f"cannot reach the dask scheduler at {address} ({exc}); start it or use scheduler=processes") from exc
    reports: list[TaskReport] = []
    try:
        futures = client.compute(delayeds, optimize_graph=False)
        for future in as_completed(futures, loop=client.loop):
            if future.status != "finished":
                error = future.exception()
                client.cancel(futures)
                raise error if isinstance(error, BaseException) else StageError(f"task {future.key} ended as {future.status}")
            report = future.result()
            reports.append(report)
            bars.update(report)
    finally:
        client.close()
    return reports


class _Progress:
    """One bar per stage, counting samples, so the rate it shows is samples per second (log lines
    instead of bars when stderr is not a terminal: `superflow.schemas.progress`); every finished
    task's report also goes to `on_done`."""

    def __init__(self, tasks: Sequence[PlannedTask], *, enabled: bool,
                 on_done: Callable[[TaskReport], None] | None = None) -> None:
        self._on_done = on_done
        totals: dict[str, int] = {}
        for task in tasks:
            totals[task.stage] = totals.get(task.stage, 0) + len(task.unit.samples)
        self._bars = {
            stage: progress_bar(total=total, desc=stage, unit="sample", position=i, enabled=enabled)
            for i, (stage, total) in enumerate(totals.items())
        }
        self._quarantined = dict.fromkeys(totals, 0)

    def update(self, report: TaskReport) -> None:
        bar = self._bars.get(report.stage)
        if bar is not None:
            bar.update(report.samples + report.skipped)
            if report.quarantined:
                self._quarantined[report.stage] += report.quarantined
                bar.set_postfix(quarantined=self._quarantined[report.stage], refresh=False)
        if self._on_done is not None:
            self._on_done(report)

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
