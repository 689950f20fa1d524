"""Typed stage cores as engine stages: a pure function of typed inputs to typed outputs.

A core names its inputs by its parameters and gets its config slice as one typed `settings` object::

    def project(record: KeyframeRecord, scan: LidarScan, calibration: Calibration) -> tuple[LidarScan, PixelPairs]
    def unify(superpixels: SampleSuperpixels, points: LidarScan, pairs: PixelPairs, settings: UnifySettings) -> Superpoints

`sample_stage` calls the core once per sample: each parameter receives that sample's value of the
input of the same name (an upstream output, or a per-sample external input read on demand), except
those listed in `unit_inputs`, which receive the unit's one value (a fitted model, a shard path). A
SuperFlowError raised for a sample quarantines that sample, with the stage name and the message as
its reason. `unit_stage` calls the core once per unit with `samples` and each input as a mapping
token -> value, for steps that need the whole unit at once (temporal neighbours, packing a shard).

`settings` is built from the stage's `config_keys`: the field names of its dataclass are the last
parts of the dotted keys (`("dataset.cameras", "superpixels")` -> `cameras`, `superpixels`). A core
without `settings` may still declare config keys: they are then in the stage's fingerprint because they
configure one of its unit inputs (the superpixel backend, the teacher), which the input side builds. Outputs
are returned as values (a tuple for several outputs, in declared order) and stored field by field.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.dag.stage import SampleLoader, Stage, StageContext, StageResult
from superflow.pipeline.base.errors import StageError
from superflow.schemas.errors import SuperFlowError

SETTINGS = "settings"
SAMPLES = "samples"


@dataclass(frozen=True)
class _TypedRun:
    """The engine-facing `run(ctx)` of a typed core (picklable: the core is a module-level function)."""

    stage: str
    core: Callable[..., Any]
    params: tuple[str, ...]
    outputs: tuple[str, ...]
    settings_type: type | None
    unit_inputs: tuple[str, ...]
    per_sample: bool

    def __call__(self, ctx: StageContext) -> StageResult:
        extra: dict[str, Any] = {}
        if self.settings_type is not None:
            extra[SETTINGS] = build_settings(self.settings_type, ctx.config, stage=self.stage)
        return self._per_sample(ctx, extra) if self.per_sample else self._per_unit(ctx, extra)

    def _per_sample(self, ctx: StageContext, extra: dict[str, Any]) -> StageResult:
        outputs: dict[str, dict[str, Any]] = {name: {} for name in self.outputs}
        quarantined: dict[str, str] = {}
        for token in ctx.samples:
            try:
                args = {p: self._sample_value(ctx.inputs[p], p, token) for p in self.params}
                values = self._as_outputs(self.core(**args, **extra))
            except SuperFlowError as err:
                quarantined[token] = f"{self.stage}: {err}"
                continue
            for name, value in zip(self.outputs, values):
                outputs[name][token] = value
        return StageResult(outputs=outputs, quarantined=quarantined)

    def _per_unit(self, ctx: StageContext, extra: dict[str, Any]) -> StageResult:
        quarantined: dict[str, str] = {}
        loaded: dict[str, dict[str, Any]] = {}
        for p in self.params:
            value = ctx.inputs[p]
            if isinstance(value, SampleLoader):
                loaded[p] = {}
                for token in ctx.samples:
                    if token in quarantined:
                        continue
                    try:
                        loaded[p][token] = value(token)
                    except SuperFlowError as err:
                        quarantined[token] = f"{self.stage}: {err}"
        active = tuple(t for t in ctx.samples if t not in quarantined)
        args: dict[str, Any] = {}
        for p in self.params:
            value = loaded.get(p, ctx.inputs[p])
            args[p] = value if p in self.unit_inputs else {t: value[t] for t in active}
        values = self._as_outputs(self.core(**{SAMPLES: active}, **args, **extra))
        return StageResult(outputs=dict(zip(self.outputs, values)), quarantined=quarantined)

    def _sample_value(self, value: Any, name: str, token: str) -> Any:
        if name in self.unit_inputs:
            return value
        if isinstance(value, SampleLoader):
            return value(token)
        return value[token]

    def _as_outputs(self, result: Any) -> tuple[Any, ...]:
        if len(self.outputs) == 1:
            return (result,)
        if not isinstance(result, tuple) or len(result) != len(self.outputs):
            raise StageError(f"stage {self.stage!r} must return a tuple of its {len(self.outputs)} outputs {self.outputs}")
        return result


def build_settings(settings_type: type, config: Mapping[str, Any], *, stage: str) -> Any:
    """The stage's typed settings from its config slice (dotted key -> value)."""
    values = {key.rsplit(".", 1)[-1]: value for key, value in config.items()}
    try:
        return settings_type(**values)
    except TypeError as exc:
        raise StageError(f"stage {stage!r}: its config keys {sorted(config)} do not match the fields of "
                         f"{settings_type.__name__} ({exc}); the field names must be the keys' last parts") from None


def _signature(core: Callable[..., Any], *, skip: tuple[str, ...]) -> tuple[tuple[str, ...], type | None]:
    parameters = inspect.signature(core).parameters
    params = tuple(p for p in parameters if p not in skip)
    settings_type = None
    if SETTINGS in parameters:
        annotation = parameters[SETTINGS].annotation
        # Only the settings annotation is resolved (a string under `from __future__ import annotations`),
        # so the other parameters' types may be imported for type checking only.
        settings_type = eval(annotation, core.__globals__) if isinstance(annotation, str) else annotation  # noqa: S307
        if not isinstance(settings_type, type):
            raise StageError(f"{core.__qualname__}: the settings parameter must be annotated with a dataclass")
    return params, settings_type


def _stage(name: str, version: int, core: Callable[..., Any], *, outputs: tuple[str, ...], config_keys: tuple[str, ...],
           unit_inputs: tuple[str, ...], per_sample: bool) -> Stage:
    params, settings_type = _signature(core, skip=(SETTINGS, SAMPLES))
    if settings_type is not None and not config_keys:
        raise StageError(f"stage {name!r}: its core takes `settings` but the stage declares no config_keys")
    if not per_sample and SAMPLES not in inspect.signature(core).parameters:
        raise StageError(f"stage {name!r}: a unit stage's core takes `samples`")
    run = _TypedRun(name, core, params, outputs, settings_type, unit_inputs, per_sample)
    return Stage(name, version, params, outputs, run, config_keys=config_keys)


def sample_stage(name: str, version: int, core: Callable[..., Any], *, outputs: tuple[str, ...],
                 config_keys: tuple[str, ...] = (), unit_inputs: tuple[str, ...] = ()) -> Stage:
    """A stage whose core runs once per sample (see the module docstring)."""
    return _stage(name, version, core, outputs=outputs, config_keys=config_keys, unit_inputs=unit_inputs, per_sample=True)


def unit_stage(name: str, version: int, core: Callable[..., Any], *, outputs: tuple[str, ...],
               config_keys: tuple[str, ...] = (), unit_inputs: tuple[str, ...] = ()) -> Stage:
    """A stage whose core runs once per unit on all its samples (see the module docstring)."""
    return _stage(name, version, core, outputs=outputs, config_keys=config_keys, unit_inputs=unit_inputs, per_sample=False)
