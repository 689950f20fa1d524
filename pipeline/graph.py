"""The pipeline's stages, listed explicitly in one place, with their declared inputs and outputs.

    dataset ─┬─ calibrate ──┬─ project ─┬─ unify ─┬─ sweeps ───┬─ write
             ├─ superpixels ┴───────────┘         └─ features ─┤
             └─ neighbours ────────────────────────────────────┘
    clusters (dataset-level step, OUT/clusters/) ──> superpixels

`build_graph` orders them by their inputs and outputs and refuses cycles and duplicate outputs. Each
stage's fingerprint covers its name, its version, its slice of the config (`config_keys`) and its
inputs' fingerprints: change `superpixels.slic_fast.slic.n_segments` and superpixels, unify, sweeps,
features and write become stale, while calibrate and project stay up to date; change `calibrate.dt_s`
and only neighbours and write re-run.

Dataset-level steps (`DATASET_STEPS`) are computed once per dataset, not per unit: `run_preprocess`
brings each one up to date *before* the unit graph runs, and its artifact enters the graph as the
external input of the same name. There is one, `clusters` (`pipeline/stages/clusters.py`): the k-means
of `superpixels.backend=feature_clusters`, stored in `OUT/clusters/clusters.npz` (schema id + version,
written atomically). Its fingerprint covers the step's name and version, its config slice, the dataset
and the sampled images; it is stored in the artifact (reused when equal, refitted otherwise) and is the
fingerprint of the "clusters" input, so a refit makes superpixels and everything downstream stale.
The model files the stages read through their config (`superpixel_model`: the ONNX superpixel model,
its sidecar and text embeddings; `teacher_weights`: the teacher's checkpoint) are inputs too, by size
and mtime_ns: re-exporting a model to the same path re-runs superpixels (or features) and what follows.
For other backends the input is empty with a constant fingerprint, and nothing is fitted.

Stage versions: unify, sweeps and features 2 (view consistency rewrites the minority instances'
classes on the images, docs/VIEW_CONSISTENCY.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from superflow.pipeline.dag import Stage, StageGraph, build_graph
from superflow.pipeline.stages import clusters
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

EXTERNAL_INPUTS = ("dataset", "shard_path", "clusters", "superpixel_model", "teacher_weights")


@dataclass(frozen=True)
class DatasetStep:
    """A step run once per dataset before the unit graph (see the module docstring).

    `config_keys` document its config slice (its fingerprint covers them); `consumers` are the stages
    that read its artifact: the step is brought up to date only when a run needs one of them.
    """

    name: str
    version: int
    config_keys: tuple[str, ...]
    consumers: tuple[str, ...]


DATASET_STEPS: tuple[DatasetStep, ...] = (
    DatasetStep(clusters.STEP_NAME, clusters.STEP_VERSION, clusters.CLUSTERS_CONFIG_KEYS, ("superpixels",)),
)

STAGES: tuple[Stage, ...] = (
    Stage("calibrate", 2, ("dataset",), ("calibration",), run_calibrate, config_keys=("dataset.cameras",)),
    Stage("neighbours", 1, ("dataset",), ("neighbours",), run_neighbours, config_keys=("calibrate.dt_s",)),
    Stage("superpixels", 2, ("dataset", "clusters", "superpixel_model"), ("superpixels",), run_superpixels,
          config_keys=("dataset.cameras", "superpixels")),
    Stage("project", 1, ("dataset", "calibration"), ("points", "pairs"), run_project),
    Stage("unify", 2, ("superpixels", "points", "pairs"), ("superpoints",), run_unify,
          config_keys=("superpixels", "unify.view_consistency")),
    Stage("sweeps", 2, ("dataset", "calibration", "points", "superpixels", "superpoints"), ("dense",), run_sweeps,
          config_keys=("sweeps.num_sweeps",)),
    Stage("features", 2, ("dataset", "superpixels", "superpoints", "teacher_weights"), ("features",), run_features,
          config_keys=("dataset.cameras", "features")),
    Stage("write", 3, ("dataset", "shard_path", "calibration", "neighbours", "points", "pairs", "superpoints", "dense",
                       "features"),
          ("frames",), run_write, config_keys=("dataset.name", "dataset.version", "dataset.cameras", "superpixels.backend")),
)


def pipeline_graph() -> StageGraph:
    """The checked, ordered graph of `STAGES`."""
    return build_graph(STAGES, external_inputs=EXTERNAL_INPUTS)


def stage_names() -> tuple[str, ...]:
    """The stage names in run order (what `--stage` accepts)."""
    return pipeline_graph().names
