"""What a stage is: a named, versioned pure function of one work unit's inputs and its config slice.

A stage never reads or writes files itself; the engine loads its inputs, calls `run`, and stores what
it returns (see `store.py`). Statuses of samples are explicit: a stage reports a sample it cannot
process in `StageResult.quarantined` (token -> reason), or raises a `SuperFlowError` to quarantine the
whole unit. Any other exception is a bug and stops the run.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from superflow.pipeline.dag.units import NAME_PATTERN, WorkUnit
from superflow.pipeline.base.errors import StageError

STATUS_OK = "ok"
STATUS_QUARANTINED = "quarantined"  # this stage could not process the sample
STATUS_SKIPPED = "skipped"  # an upstream stage quarantined the sample, so this one never saw it


@dataclass(frozen=True)
class StageContext:
    """Everything a stage's `run` may look at for one work unit.

    `samples` are the unit's sample tokens, in time order, minus those an upstream stage quarantined.
    `inputs` maps each name in `Stage.inputs` to its value for this unit (as the producing stage
    returned it, or as the external input loaded it). `config` maps each of `Stage.config_keys` to the
    value at that dotted key of the run's config (a nested dataclass stays a dataclass).
    """

    unit: WorkUnit
    samples: tuple[str, ...]
    inputs: Mapping[str, Any]
    config: Mapping[str, Any]


@dataclass(frozen=True)
class StageResult:
    """What a stage returns: one value per declared output, and the samples it had to quarantine.

    Output values are stored pickle-free (see `codec.py`): nested dicts with str keys, lists, tuples,
    numpy arrays and JSON scalars. By convention per-sample values are dicts keyed by sample token.
    """

    outputs: Mapping[str, Any]
    quarantined: Mapping[str, str] = field(default_factory=dict)


StageFn = Callable[[StageContext], "StageResult | Mapping[str, Any]"]


@dataclass(frozen=True)
class SampleLoader:
    """A per-sample external input bound to its unit: `loader(token)` reads that sample's value."""

    load: Callable[[WorkUnit, str], Any]
    unit: WorkUnit

    def __call__(self, token: str) -> Any:
        return self.load(self.unit, token)


@dataclass(frozen=True)
class Stage:
    """One node of the stage graph.

    `inputs` name artifacts produced by other stages' `outputs`, or external inputs (such as
    "dataset") declared to `build_graph`. `config_keys` are dotted keys of the run's config; their
    values are the stage's config slice, part of its fingerprint. Bump `version` whenever `run`
    changes what it computes: that makes this stage and everything downstream stale.
    `run` must be importable (a module-level function) so that dask can ship it to worker processes.
    """

    name: str
    version: int
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    run: StageFn
    config_keys: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise StageError(f"stage name {self.name!r} must match {NAME_PATTERN.pattern} (it becomes a folder name)")
        if isinstance(self.version, bool) or not isinstance(self.version, int) or self.version < 0:
            raise StageError(f"stage {self.name!r}: version must be an int >= 0, got {self.version!r}")
        for kind in ("inputs", "outputs", "config_keys"):
            values = getattr(self, kind)
            if isinstance(values, str) or not isinstance(values, tuple):
                raise StageError(f"stage {self.name!r}: {kind} must be a tuple of str, got {values!r}")
            if len(set(values)) != len(values):
                raise StageError(f"stage {self.name!r}: {kind} lists a name twice: {values!r}")
            bad = [v for v in values if not isinstance(v, str) or not NAME_PATTERN.match(v)]
            if kind != "config_keys" and bad:
                raise StageError(f"stage {self.name!r}: {kind} names must match {NAME_PATTERN.pattern}, got {bad!r}")
        if not callable(self.run):
            raise StageError(f"stage {self.name!r}: run must be callable, got {self.run!r}")


def normalize_result(stage: Stage, ctx: StageContext, result: object) -> StageResult:
    """Check what `stage.run` returned against its declaration; a mismatch is a bug (StageError)."""
    if isinstance(result, Mapping):
        result = StageResult(outputs=result)
    if not isinstance(result, StageResult):
        raise StageError(f"stage {stage.name!r} returned {type(result).__name__}; return a StageResult or a dict of its outputs")
    got, declared = set(result.outputs), set(stage.outputs)
    if got != declared:
        raise StageError(
            f"stage {stage.name!r} on unit {ctx.unit.unit_id!r} returned outputs {sorted(got)}, "
            f"but declares {sorted(declared)}; make run() return exactly its declared outputs"
        )
    active = set(ctx.samples)
    strangers = [t for t in result.quarantined if t not in active]
    if strangers:
        raise StageError(f"stage {stage.name!r} quarantined samples it was not given: {strangers[:5]!r}")
    bad = [t for t, reason in result.quarantined.items() if not isinstance(reason, str) or not reason]
    if bad:
        raise StageError(f"stage {stage.name!r} quarantined {bad[:5]!r} without a reason; give a non-empty str")
    return result
