"""Shared helpers of the end-to-end pipeline tests (tests/pipeline/run/test_run*.py, tests/pipeline/tools/, tests/pipeline/cli/).

`baseline_output` runs the whole pipeline on `tiny_world` once per test session (sync scheduler) and
hands every caller the same read-only folder; tests that need to change an output copy it first with
`copy_output`. The fingerprints do not cover the output folder's location, so a copy is fully up to date.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from click.testing import CliRunner, Result

from superflow.cli import pipeline_main as main
from superflow.pipeline.dag import RunOptions, RunSummary
from superflow.pipeline.run.preprocess import PreprocessResult, run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.schemas import SHARD
from superflow.schemas.config import resolve_config

# The demo teacher on small inputs: pooling, not the network, then dominates the features stage. It
# also checks that overriding one teacher field keeps the others' defaults (name stays "demo").
FAST = ("features.teacher.input_size=[56,112]",)

_BASELINE: dict[Path, Path] = {}
_KEPT_BASELINE: dict[Path, Path] = {}


def tiny_config(world: Any, *overrides: str) -> PipelineConfig:
    """The pipeline config for `world` (a TinyWorld), fast teacher settings, then `overrides`."""
    base = (f"dataset.dataroot={world.dataroot}", f"dataset.version={world.version}", *FAST)
    return resolve_config(PipelineConfig, None, base + overrides)


def cli_args(world: Any, out: Path, *extra: str, scheduler: str = "sync") -> list[str]:
    """`superflow-pipeline run` arguments for `world` into `out`; `extra` are options or overrides."""
    return ["run", "--dataset", "nuscenes", "--dataroot", str(world.dataroot), "--version", world.version,
            "--out", str(out), "--scheduler", scheduler, "--no-progress", *FAST, *extra]


def invoke(args: Sequence[str]) -> Result:
    """Run the `superflow-pipeline` CLI in-process (much faster than a subprocess that imports torch)."""
    return CliRunner().invoke(main, ["--log-level", "WARNING", *args], catch_exceptions=False)


def run_sync(world: Any, out: Path, *overrides: str, **options: Any) -> PreprocessResult:
    """`run_preprocess` on `world` with the sync scheduler and no progress bars."""
    return run_preprocess(tiny_config(world, *overrides), out, RunOptions(scheduler="sync", progress=False, **options))


def baseline_output(tmp_path_factory: pytest.TempPathFactory, world: Any) -> Path:
    """The output of one uninterrupted sync run on `world`, made once per session. Do not modify it."""
    key = Path(world.dataroot)
    if key not in _BASELINE:
        out = tmp_path_factory.mktemp("baseline") / "out"
        result = run_sync(world, out)
        if not result.summary.ok or not result.frames_written:
            raise RuntimeError(f"the baseline run failed:\n{result.summary.format()}")
        _BASELINE[key] = out
    return _BASELINE[key]


def kept_baseline_output(tmp_path_factory: pytest.TempPathFactory, world: Any) -> Path:
    """As `baseline_output`, run with `keep_intermediates`: every stage output stays in OUT/work, for the
    tests of stage-level reuse and of the stored outputs themselves. Do not modify it."""
    key = Path(world.dataroot)
    if key not in _KEPT_BASELINE:
        out = tmp_path_factory.mktemp("kept_baseline") / "out"
        result = run_sync(world, out, keep_intermediates=True)
        if not result.summary.ok or not result.frames_written:
            raise RuntimeError(f"the kept baseline run failed:\n{result.summary.format()}")
        _KEPT_BASELINE[key] = out
    return _KEPT_BASELINE[key]


def copy_output(src: Path, dst: Path) -> Path:
    """A writable copy of an output folder."""
    shutil.copytree(src, dst)
    return dst


def keyframe_tokens(world: Any) -> list[str]:
    """The world's keyframe tokens in time order (its single scene)."""
    scenes = open_adapter(adapter_entry("nuscenes"), str(world.dataroot), world.version, num_sweeps=2).scenes()
    return [t for s in scenes for t in s.sample_tokens]


def frames_rows(out: Path) -> list[dict[str, Any]]:
    return pq.read_table(out / "frames.parquet").to_pylist()


def read_shard(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Every declared array and the attributes of a shard, read with plain zarr."""
    group = zarr.open_group(path, mode="r")
    return {key: group[key][...] for key, _ in SHARD.arrays()}, group.attrs.asdict()


def assert_same_output(a: Path, b: Path) -> None:
    """Two outputs hold the same frames.parquet and shards with equal array values and attributes."""
    assert pq.read_table(a / "frames.parquet").equals(pq.read_table(b / "frames.parquet"))
    shards_a = sorted(p.relative_to(a) for p in (a / "shards").glob("*.zarr"))
    assert shards_a == sorted(p.relative_to(b) for p in (b / "shards").glob("*.zarr"))
    for rel in shards_a:
        arrays_a, attrs_a = read_shard(a / rel)
        arrays_b, attrs_b = read_shard(b / rel)
        assert attrs_a == attrs_b
        for key, values in arrays_a.items():
            np.testing.assert_array_equal(values, arrays_b[key], err_msg=f"{rel}/{key}")


def actions(summary: RunSummary) -> dict[str, str]:
    """Per stage: "run" if any unit was computed in this run, else "current"."""
    return {s.stage: "run" if s.units_run else "current" for s in summary.stages}
