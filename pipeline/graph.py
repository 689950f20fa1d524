"""The pipeline's stages, listed explicitly in one place, with their declared inputs and outputs.

    dataset ─┬─ calibrate ──┬─ project ─┬─ unify ─┬─ sweeps ───┬─ write
             ├─ superpixels ┴───────────┘         └─ features ─┤
             └─ neighbours ────────────────────────────────────┘

`build_graph` orders them by their inputs and outputs and refuses cycles and duplicate outputs. Each
stage's fingerprint covers its name, its version, its slice of the config (`config_keys`) and its
inputs' fingerprints: change `superpixels.slic_fast.slic.n_segments` and superpixels, unify, sweeps,
features and write become stale, while calibrate and project stay up to date; change `calibrate.dt_s`
and only neighbours and write re-run.
"""

from __future__ import annotations

from superflow.pipeline.dag import Stage, StageGraph, build_graph
from superflow.pipeline.stages.wrappers import (
    run_calibrate,
    run_features,
    run_neighbours,
    run_project,
    run_superpixels,
    run_sweeps,
    run_unify,
)
from superflow.pipeline.stages.write import run_write

EXTERNAL_INPUTS = ("dataset", "shard_path")

STAGES: tuple[Stage, ...] = (
    Stage("calibrate", 2, ("dataset",), ("calibration",), run_calibrate, config_keys=("dataset.cameras",)),
    Stage("neighbours", 1, ("dataset",), ("neighbours",), run_neighbours, config_keys=("calibrate.dt_s",)),
    Stage("superpixels", 1, ("dataset",), ("superpixels",), run_superpixels,
          config_keys=("dataset.cameras", "superpixels")),
    Stage("project", 1, ("dataset", "calibration"), ("points", "pairs"), run_project),
    Stage("unify", 2, ("superpixels", "points", "pairs"), ("superpoints",), run_unify,
          config_keys=("superpixels", "unify.view_consistency")),
    Stage("sweeps", 2, ("dataset", "calibration", "points", "superpixels", "superpoints"), ("dense",), run_sweeps,
          config_keys=("sweeps.num_sweeps",)),
    Stage("features", 2, ("dataset", "superpixels", "superpoints"), ("features",), run_features,
          config_keys=("dataset.cameras", "features")),
    Stage("write", 2, ("dataset", "shard_path", "calibration", "neighbours", "points", "pairs", "superpoints", "dense",
                       "features"),
          ("frames",), run_write, config_keys=("dataset.name", "dataset.version", "dataset.cameras", "superpixels.backend")),
)


def pipeline_graph() -> StageGraph:
    """The checked, ordered graph of `STAGES`."""
    return build_graph(STAGES, external_inputs=EXTERNAL_INPUTS)


def stage_names() -> tuple[str, ...]:
    """The stage names in run order (what `--stage` accepts)."""
    return pipeline_graph().names
