"""The method, as one list: the stages that turn a dataset into training shards, in order.

Each line is one stage: its name, its version, its pure core (a function of typed inputs to typed
outputs, `superflow.pipeline.dag.typed`), what it outputs and the config keys it depends on. A core's
parameters name its inputs: outputs of earlier stages, or the run's inputs (read on the worker by the
input side, `superflow.pipeline.run.dataset_inputs` and `superflow.pipeline.run.model_inputs`):

    record, scan, sweeps, images        the dataset, per sample, through its adapter
    segmenter, teacher                  the superpixel backend and the frozen 2D teacher
    shard_path                          where the unit's shard goes

    record ─ calibrate ─┬──────────── project ─┬─ unify ─┬─ sweeps ───┬─ write ─> shard, frames
    images ─ superpixels ┴──── (teacher maps) ─┼─────────┴─ features ─┤
    record ─ neighbours ───────────────────────┴──────────────────────┘

Every stage's fingerprint covers its name, version, config slice and its inputs' fingerprints: change
`superpixels.slic_fast.slic.n_segments` and superpixels, unify, sweeps, features and write become
stale while calibrate and project stay up to date; change `calibrate.dt_s` and only neighbours and
write re-run. "shard" leaves the store: the run's sink writes it under OUT/shards/.

Dataset-level steps (`DATASET_STEPS`) run once per dataset, before the unit graph: `clusters`, the
k-means of `superpixels.backend=feature_clusters` (`stages/clusters.py`, `dataset_steps.py`), which
reaches the superpixels stage inside its `segmenter` input.

A camera-free dataset (SemanticKITTI, or `layout=scans`) runs `SCAN_STAGES`: its labelled scans are
packed into `superflow.scans` groups for downstream training and evaluation, through the same engine.
"""

from __future__ import annotations

from dataclasses import dataclass

from superflow.pipeline.dag import Stage, StageGraph, build_graph, sample_stage, unit_stage
from superflow.pipeline.stages import clusters
from superflow.pipeline.stages.calibrate import calibrate_sample
from superflow.pipeline.stages.features import pool_features
from superflow.pipeline.stages.neighbours import find_neighbours
from superflow.pipeline.stages.project import project_sample
from superflow.pipeline.stages.scans import check_scan, write_scans
from superflow.pipeline.stages.superpixels import segment_sample
from superflow.pipeline.stages.sweeps import aggregate_sweeps
from superflow.pipeline.stages.unify import unify_sample
from superflow.pipeline.stages.write import write_shard

RUN_INPUTS = ("record", "scan", "sweeps", "images", "segmenter", "teacher", "shard_path")
# What the stage cores import lazily (the driver builds the graph without them): the workers' server
# imports them once, before the first task, so no worker pays for torch on its first sample.
WORKER_IMPORTS = ("torch", "superflow.pipeline.superpixels.backends", "superflow.pipeline.teachers.catalog",
                  "superflow.pipeline.teachers.pooling")
RUN_OUTPUTS = ("shard",)  # written by the run's sink, not stored

STAGES: tuple[Stage, ...] = (
    sample_stage("calibrate", 2, calibrate_sample, outputs=("calibration",), config_keys=("dataset.cameras",)),
    unit_stage("neighbours", 3, find_neighbours, outputs=("neighbours",), config_keys=("calibrate.dt_s",)),
    sample_stage("superpixels", 3, segment_sample, outputs=("superpixels", "teacher_maps"),
                 config_keys=("dataset.cameras", "superpixels", "features.teacher"), unit_inputs=("segmenter", "teacher")),
    sample_stage("project", 3, project_sample, outputs=("pairs",)),
    sample_stage("unify", 4, unify_sample, outputs=("superpoints",), config_keys=("unify.view_consistency",)),
    sample_stage("sweeps", 4, aggregate_sweeps, outputs=("dense",), config_keys=("sweeps.num_sweeps",)),
    sample_stage("features", 4, pool_features, outputs=("features",), config_keys=("features.align_corners",)),
    unit_stage("write", 5, write_shard, outputs=("shard", "frames"), unit_inputs=("shard_path",),
               config_keys=("dataset.name", "dataset.version", "dataset.cameras", "superpixels.backend")),
)

SCAN_STAGES: tuple[Stage, ...] = (
    sample_stage("points", 2, check_scan, outputs=("points",), unit_inputs=("dataset_info",)),
    unit_stage("write", 1, write_scans, outputs=("shard", "frames"), unit_inputs=("shard_path", "dataset_info")),
)
SCAN_INPUTS = ("record", "scan", "dataset_info", "shard_path")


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


def pipeline_graph(layout: str = "shards") -> StageGraph:
    """The checked, ordered graph of `STAGES` (layout "shards") or `SCAN_STAGES` (layout "scans")."""
    if layout == "scans":
        return build_graph(SCAN_STAGES, external_inputs=SCAN_INPUTS, external_outputs=RUN_OUTPUTS)
    return build_graph(STAGES, external_inputs=RUN_INPUTS, external_outputs=RUN_OUTPUTS)


def stage_names(layout: str = "shards") -> tuple[str, ...]:
    """The stage names in run order (what `--stage` accepts)."""
    return pipeline_graph(layout).names
