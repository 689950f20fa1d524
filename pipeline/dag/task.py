"""The body of one dask task: run one stage on one unit, store the result, return a small report.

Runs on a worker. Reads the unit's inputs (upstream outputs from the store, external inputs through
their loaders), calls the stage's pure function on the samples no upstream stage quarantined, writes
the outputs and then the sidecar. Only the small `TaskReport` travels back to the driver.
"""

from __future__ import annotations

import os
import socket
import sys
import time
import traceback
from collections.abc import Mapping
import dataclasses
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.dag.plan import ExternalInput, ExternalOutput
from superflow.pipeline.dag.stage import (
    STATUS_OK,
    STATUS_QUARANTINED,
    STATUS_SKIPPED,
    SampleLoader,
    Stage,
    StageContext,
    normalize_result,
)
from superflow.pipeline.dag.store import ArtifactStore, SampleState, Sidecar
from superflow.pipeline.dag.units import WorkUnit
from superflow.pipeline.base.errors import StageError, disk_error
from superflow.schemas.errors import SuperFlowError


@dataclass(frozen=True)
class TaskSpec:
    """Everything a worker needs for one (stage, unit); pickled into the dask graph."""

    stage: Stage
    unit: WorkUnit
    fingerprint: str
    input_fingerprints: Mapping[str, str]  # input name -> fingerprint
    producers: Mapping[str, str]  # upstream stage -> the fingerprint its sidecar must carry
    artifact_producers: Mapping[str, str]  # input artifact (read from the store) -> upstream stage
    externals: Mapping[str, ExternalInput]  # only the ones this stage reads
    config: Mapping[str, Any]
    config_canonical: Any
    store: ArtifactStore
    strict: bool
    single_thread: bool  # in a worker process: pin torch to one thread
    sinks: Mapping[str, ExternalOutput] = dataclasses.field(default_factory=dict)  # outputs that leave the store


@dataclass(frozen=True)
class TaskReport:
    """What a finished task sends back to the driver: counts and timings, never data."""

    stage: str
    unit: str
    samples: int  # samples the stage function was given
    quarantined: int
    skipped: int
    started_at: float
    finished_at: float


def execute_task(spec: TaskSpec, *upstream_reports: object) -> TaskReport:
    """Run `spec.stage` on `spec.unit`. `upstream_reports` are only there to order the dask graph.

    A SuperFlowError from the stage or from loading an input quarantines the whole unit. With
    `spec.strict`, any quarantine raises StageError instead and leaves no sidecar, so a re-run retries
    the unit. An OSError (a full or read-only disk) stops the run as a one-line DiskError. Any other
    exception is a bug: it is raised as StageError with the traceback attached.
    """
    try:
        return _execute_task(spec)
    except OSError as exc:
        raise disk_error(exc, f"stage {spec.stage.name!r} on unit {spec.unit.unit_id!r}") from None


def _execute_task(spec: TaskSpec) -> TaskReport:
    if spec.single_thread:
        _pin_threads()
    started = time.time()
    blocked = _blocked_samples(spec)
    active = tuple(t for t in spec.unit.samples if t not in blocked)
    quarantined: dict[str, str] = {}
    outputs: Mapping[str, Any] | None = None
    if active:
        # Upstream outputs are loaded outside the try: a corrupt file there is not this unit's data
        # problem, and must stop the run rather than quarantine the unit.
        inputs = _load_upstream(spec)
        inputs.update(_load_run_stoppers(spec))
        try:
            for name, external in spec.externals.items():
                if name in inputs:
                    continue
                inputs[name] = SampleLoader(external.load, spec.unit) if external.per_sample else external.load(spec.unit)
            inputs = {name: inputs[name] for name in spec.stage.inputs}
            ctx = StageContext(unit=spec.unit, samples=active, inputs=inputs, config=spec.config)
            raw = spec.stage.run(ctx)
        except SuperFlowError as exc:
            quarantined = {t: f"{type(exc).__name__}: {exc}" for t in active}
        except OSError:
            raise  # the disk, not the data nor the code: execute_task says so in one line
        except Exception as exc:
            raise StageError(
                f"stage {spec.stage.name!r} crashed on unit {spec.unit.unit_id!r} with {type(exc).__name__}: {exc}. "
                f"This is a bug, not a data problem (a stage reports bad data by raising a SuperFlowError or "
                f"quarantining samples); finished units are kept, so fix it and re-run.\n{traceback.format_exc()}"
            ) from None
        else:
            result = normalize_result(spec.stage, ctx, raw)
            outputs, quarantined = result.outputs, dict(result.quarantined)
    if spec.strict and quarantined:
        token, reason = next(iter(quarantined.items()))
        raise StageError(f"strict run stopped: stage {spec.stage.name!r} quarantined sample {token!r} of unit {spec.unit.unit_id!r}: {reason}")
    written: dict[str, Any] = {}
    if outputs is not None and spec.sinks:
        for name, sink in spec.sinks.items():
            if outputs[name] is not None:
                written[name] = sink.write(spec.unit, outputs[name])
        outputs = {name: value for name, value in outputs.items() if name not in spec.sinks}
    has_data = outputs is not None and bool(outputs)
    data_bytes = None
    if has_data:
        data_bytes = spec.store.write_outputs(spec.stage.name, spec.unit.unit_id, outputs).stat().st_size  # type: ignore[arg-type]
    else:
        spec.store.data_path(spec.stage.name, spec.unit.unit_id).unlink(missing_ok=True)  # an earlier run's, now stale
    finished = time.time()
    spec.store.write_sidecar(
        Sidecar(
            stage=spec.stage.name,
            unit=spec.unit.unit_id,
            version=spec.stage.version,
            fingerprint=spec.fingerprint,
            samples=_states(spec.unit, blocked, quarantined),
            has_data=has_data,
            inputs=dict(spec.input_fingerprints),
            sinks=written,
            data_bytes=data_bytes,
            config=spec.config_canonical,
            started_at=started,
            finished_at=finished,
            worker=f"{socket.gethostname()}:{os.getpid()}",
        )
    )
    return TaskReport(spec.stage.name, spec.unit.unit_id, len(active), len(quarantined), len(blocked), started, finished)


def _blocked_samples(spec: TaskSpec) -> dict[str, str]:
    """Samples some upstream stage did not process: token -> reason, naming the stage that quarantined it."""
    blocked: dict[str, str] = {}
    for stage, fingerprint in spec.producers.items():
        sidecar = spec.store.read_sidecar(stage, spec.unit.unit_id)
        if sidecar is None or sidecar.fingerprint != fingerprint:
            raise StageError(
                f"stage {spec.stage.name!r} needs {stage!r} for unit {spec.unit.unit_id!r}, but its sidecar is "
                f"missing or stale; is another run writing to the same output folder?"
            )
        for token, state in sidecar.samples.items():
            if token in blocked or state.status == STATUS_OK:
                continue
            # A skipped sample's reason already names the stage that quarantined it: pass it on as is.
            blocked[token] = f"quarantined by {stage}: {state.reason}" if state.status == STATUS_QUARANTINED else str(state.reason)
    return blocked


def _load_run_stoppers(spec: TaskSpec) -> dict[str, Any]:
    """The external inputs whose load errors stop the run (`ExternalInput.stops_run`: model files)."""
    values: dict[str, Any] = {}
    for name, external in spec.externals.items():
        if external.stops_run and not external.per_sample:
            try:
                values[name] = external.load(spec.unit)
            except SuperFlowError as exc:
                raise StageError(f"stage {spec.stage.name!r} cannot run: its input {name!r} is unusable: "
                                 f"{type(exc).__name__}: {exc}") from None
            except OSError:
                raise  # the disk: execute_task says so in one line
            except Exception as exc:
                raise StageError(f"building the input {name!r} of stage {spec.stage.name!r} crashed with "
                                 f"{type(exc).__name__}: {exc}. This is a bug; finished units are kept, so fix it "
                                 f"and re-run.\n{traceback.format_exc()}") from None
    return values


def _load_upstream(spec: TaskSpec) -> dict[str, Any]:
    values: dict[str, Any] = {}
    wanted: dict[str, list[str]] = {}
    for name, stage in spec.artifact_producers.items():
        wanted.setdefault(stage, []).append(name)
    for stage, names in wanted.items():  # only the outputs this stage reads, not all of its producer's
        values.update(spec.store.read_outputs(stage, spec.unit.unit_id, names))
    return values


def _states(unit: WorkUnit, blocked: Mapping[str, str], quarantined: Mapping[str, str]) -> dict[str, SampleState]:
    states: dict[str, SampleState] = {}
    for token in unit.samples:
        if token in blocked:
            states[token] = SampleState(STATUS_SKIPPED, blocked[token])
        elif token in quarantined:
            states[token] = SampleState(STATUS_QUARANTINED, quarantined[token])
        else:
            states[token] = SampleState(STATUS_OK)
    return states


def _pin_threads() -> None:
    # The worker environment already sets OMP_NUM_THREADS=1 and friends; torch, if a stage imported
    # it, keeps its own pool and must be told. Importing torch here just to pin it would cost seconds.
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)
