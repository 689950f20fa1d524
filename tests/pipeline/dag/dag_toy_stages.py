"""Toy stages for the engine's tests: tiny, deterministic, with knobs to quarantine, fail, crash and sleep.

Graph: dataset -> double -> total -> report (report also reads dataset). Importable by module name so
that dask worker processes can unpickle the stage functions.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from superflow.pipeline.dag import ExternalInput, Stage, StageContext, StageResult, WorkUnit, build_graph, make_units
from superflow.pipeline.base.errors import DataFileError

CALLS_ENV = "SUPERFLOW_TOY_CALLS"  # a file each stage call appends "<stage> <unit>" to, when set


@dataclass(frozen=True)
class DoubleConfig:
    factor: float = 2.0
    bad: tuple[str, ...] = ()  # sample tokens to quarantine
    fail_units: tuple[str, ...] = ()  # unit ids to fail as a whole (a SuperFlowError)


@dataclass(frozen=True)
class TotalConfig:
    offset: int = 0
    crash: bool = False  # raise a plain bug (ZeroDivisionError)


@dataclass(frozen=True)
class ToyConfig:
    double: DoubleConfig = field(default_factory=DoubleConfig)
    total: TotalConfig = field(default_factory=TotalConfig)
    sleep_s: float = 0.0


def _log_call(stage: str, ctx: StageContext) -> None:
    path = os.environ.get(CALLS_ENV)
    if path:
        with open(path, "a", encoding="utf-8") as handle:
            handle.write(f"{stage} {ctx.unit.unit_id}\n")


def sample_value(token: str) -> np.ndarray:
    """The toy dataset's array for a sample token 's<n>': [n, n+1, n+2] as float32."""
    n = int(token[1:])
    return np.arange(n, n + 3, dtype=np.float32)


def load_dataset(unit: WorkUnit) -> dict[str, np.ndarray]:
    return {token: sample_value(token) for token in unit.samples}


def run_double(ctx: StageContext) -> StageResult:
    _log_call("double", ctx)
    cfg: DoubleConfig = ctx.config["double"]
    time.sleep(ctx.config["sleep_s"])
    if ctx.unit.unit_id in cfg.fail_units:
        raise DataFileError(f"unit {ctx.unit.unit_id} is unreadable")
    data = ctx.inputs["dataset"]
    bad = {t: "value is cursed" for t in ctx.samples if t in cfg.bad}
    doubled = {t: data[t] * np.float32(cfg.factor) for t in ctx.samples if t not in bad}
    return StageResult(outputs={"doubled": doubled}, quarantined=bad)


def run_total(ctx: StageContext) -> dict[str, object]:
    _log_call("total", ctx)
    time.sleep(ctx.config["sleep_s"])
    if ctx.config["total.crash"]:
        _ = 1 / 0
    doubled = ctx.inputs["doubled"]
    offset = ctx.config["total.offset"]
    sums = {t: np.float64(doubled[t].sum() + offset) for t in ctx.samples}
    return {"sums": sums, "count": len(ctx.samples)}


def run_report(ctx: StageContext) -> dict[str, object]:
    _log_call("report", ctx)
    time.sleep(ctx.config["sleep_s"])
    sums, data = ctx.inputs["sums"], ctx.inputs["dataset"]
    lines = tuple(f"{t}:{float(sums[t]):.1f}:{data[t].shape[0]}" for t in ctx.samples)
    return {"summary": {"lines": lines, "unit": ctx.unit.unit_id}}


DOUBLE = Stage("double", 1, inputs=("dataset",), outputs=("doubled",), run=run_double, config_keys=("double", "sleep_s"))
TOTAL = Stage("total", 1, inputs=("doubled",), outputs=("sums", "count"), run=run_total, config_keys=("total.offset", "total.crash", "sleep_s"))
REPORT = Stage("report", 1, inputs=("sums", "dataset"), outputs=("summary",), run=run_report, config_keys=("sleep_s",))
STAGES = (REPORT, TOTAL, DOUBLE)  # deliberately not in run order: build_graph sorts them
DATASET = ExternalInput(load=load_dataset, salt="toy-v1")


def toy_graph():  # type: ignore[no-untyped-def]
    return build_graph(STAGES, external_inputs=("dataset",))


def toy_units(n_scenes: int = 2, per_scene: int = 5, max_samples: int = 2) -> tuple[WorkUnit, ...]:
    """Scenes 'sc0', 'sc1', ... with samples 's0', 's1', ... numbered across scenes."""
    scenes = [(f"sc{i}", [f"s{i * per_scene + j}" for j in range(per_scene)]) for i in range(n_scenes)]
    return make_units(scenes, max_samples=max_samples)


def run_env_probe(ctx: StageContext) -> dict[str, object]:
    return {"env": {"omp": os.environ.get("OMP_NUM_THREADS", ""), "pid": os.getpid()}}


ENV_PROBE = Stage("envprobe", 1, inputs=("dataset",), outputs=("env",), run=run_env_probe)
