"""The method, as one list per output layout: the stages that turn a dataset into shards, in order,
with every input no stage produces and every output that leaves the store, each declared here once.

Each stage line is: its name, its version, its pure core (a function of typed inputs to typed
outputs, `superflow.pipeline.dag.typed`), what it outputs and the config keys it depends on. A core's
parameters name its inputs: outputs of earlier stages, or the layout's run inputs (`Layout.inputs`),
each read on the worker by its source:

    record, scan, sweeps, images      the dataset, per sample, through its adapter      (dataset_inputs.py)
    dataset_info                      the dataset's name and classes, once per unit      (dataset_inputs.py)
    segmenter, teacher                the superpixel backend and the frozen 2D teacher   (model_inputs.py)
    shard_path                        where the unit's group goes                        (preprocess.py)

    record ─ calibrate ─┬─ project ─┬─ unify ─┬─ sweeps ───┬─ write ─> shard (sink), frames
    scan ───────────────┘           │         │            │
    images ─ superpixels ───────────┴─────────┴─ features ─┤
    record ─ neighbours ───────────────────────────────────┘      (scan and sweeps also feed sweeps, scan write)

Outputs that leave the store: the unit sink "shard" (each unit's Zarr group, written under
OUT/shards/ or OUT/scans/) and the dataset output "frames" (every unit's frame rows merged into
OUT/frames.parquet, with OUT/manifest.parquet, once the graph has run).

Every stage's fingerprint covers its name, version, config slice and its inputs' fingerprints: change
`superpixels.slic_fast.slic.n_segments` and superpixels, unify, sweeps, features and write become
stale while calibrate and project stay up to date; change `calibrate.dt_s` and only neighbours and
write re-run.

Every stored output but `frames` is an intermediate (`INTERMEDIATES`): a unit's are deleted from
OUT/work once every stage reading them is done, the shard written and verified; the engine still knows
the unit is up to date from its sidecars (`superflow.pipeline.dag.release`).

Dataset-level steps (`Layout.dataset_steps`) run once per dataset, before the unit graph: `clusters`,
the k-means of `superpixels.backend=feature_clusters` (`clusters.py`), which reaches the superpixels
stage inside its `segmenter` input.

A camera-free dataset (SemanticKITTI, or `output.layout=scans`) runs the scans layout: its labelled
scans are packed into `superflow.scans` groups for downstream training and evaluation, through the
same engine.
"""

from __future__ import annotations

from dataclasses import dataclass

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.projection import PixelPairs
from superflow.pipeline.base.records import LidarScan
from superflow.pipeline.dag import Stage, StageGraph, build_graph, sample_stage, unit_stage
from superflow.pipeline.run import clusters
from superflow.pipeline.stages.calibrate import Calibration, calibrate_sample
from superflow.pipeline.stages.features import SampleFeatures, pool_features
from superflow.pipeline.stages.neighbours import Neighbours, find_neighbours
from superflow.pipeline.stages.project import project_sample
from superflow.pipeline.stages.scans import check_scan, write_scans
from superflow.pipeline.stages.superpixels import SampleSuperpixels, SegmentFeatures, segment_sample
from superflow.pipeline.stages.sweeps import DenseCloud, aggregate_sweeps
from superflow.pipeline.stages.unify import SuperpixelTable, Superpoints, unify_sample
from superflow.pipeline.stages.write import write_shard
from superflow.pipeline.superpixels.result import SuperpixelResult
from superflow.schemas.frames import FrameRow

# What the stage cores import lazily (the driver builds the graph without them): the workers' server
# imports them once, before the first task, so no worker pays for torch on its first sample.
WORKER_IMPORTS = ("torch", "superflow.pipeline.superpixels.backends", "superflow.pipeline.teachers.catalog",
                  "superflow.pipeline.teachers.pooling")

STAGES: tuple[Stage, ...] = (
    sample_stage("calibrate", 3, calibrate_sample, outputs=("calibration",), config_keys=("dataset.cameras",)),
    unit_stage("neighbours", 3, find_neighbours, outputs=("neighbours",), config_keys=("calibrate.dt_s",)),
    sample_stage("superpixels", 6, segment_sample, outputs=("superpixels", "segment_features"),
                 config_keys=("dataset.cameras", "superpixels", "features.teacher", "features.align_corners"),
                 unit_inputs=("segmenter", "teacher")),
    sample_stage("project", 3, project_sample, outputs=("pairs",)),
    sample_stage("unify", 5, unify_sample, outputs=("superpoints",), config_keys=("unify.view_consistency",)),
    sample_stage("sweeps", 4, aggregate_sweeps, outputs=("dense",), config_keys=("sweeps.num_sweeps",)),
    sample_stage("features", 5, pool_features, outputs=("features",)),
    unit_stage("write", 6, write_shard, outputs=("shard", "frames"), unit_inputs=("shard_path", "dataset_info"),
               config_keys=("dataset.cameras", "superpixels.backend")),
)

# Every dataclass type the stages above store, nested ones included: the work store writes and rebuilds
# these and no other (`superflow.pipeline.dag.codec`). A stage that stores a new type adds it here.
STORED_TYPES: tuple[type, ...] = (Calibration, Neighbours, SampleSuperpixels, SuperpixelResult, SegmentFeatures,
                                  PixelPairs, Superpoints, SuperpixelTable, DenseCloud, SampleFeatures, FrameRow)

# The stored outputs that only feed later stages: each unit's are deleted once every stage reading them is
# done (segment_features and superpixels once features and sweeps read them; the rest once the unit's shard
# is written and verified), unless the run keeps them (`--keep-intermediates`). `frames`, which the
# dataset output reads on every run, stays. A stage whose stored outputs all are listed here is released.
INTERMEDIATES: tuple[str, ...] = ("calibration", "neighbours", "superpixels", "segment_features", "pairs",
                                  "superpoints", "dense", "features")

SCAN_STAGES: tuple[Stage, ...] = (
    sample_stage("points", 2, check_scan, outputs=("points",), unit_inputs=("dataset_info",)),
    unit_stage("write", 2, write_scans, outputs=("shard", "frames"), unit_inputs=("shard_path", "dataset_info")),
)

# The sources of the run inputs (`RunInput.source`): who reads or builds them on the workers.
DATASET = "dataset"  # the dataset's adapter (`dataset_inputs.DatasetInputs`)
MODELS = "models"  # the networks (`model_inputs.ModelInputs`)
OUTPUT = "output"  # the output folder (`outputs.ShardPaths`)


@dataclass(frozen=True)
class RunInput:
    """An input no stage produces: its name (what core parameters call it), its source, and whether it is
    read per sample (on demand, so one bad sample quarantines only itself) or once per unit."""

    name: str
    source: str
    per_sample: bool = False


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


CLUSTERS = DatasetStep(clusters.STEP_NAME, clusters.STEP_VERSION, clusters.CLUSTERS_CONFIG_KEYS, ("superpixels",))


@dataclass(frozen=True)
class Layout:
    """One output layout: its stages, its run inputs, the outputs that leave the store (`sinks`: per
    unit, written by the run's sink; `dataset_outputs`: stored outputs merged over every unit once the
    graph has run) and its dataset-level steps. Everything a run of it reads and writes is named here."""

    name: str
    stages: tuple[Stage, ...]
    inputs: tuple[RunInput, ...]
    sinks: tuple[str, ...]
    dataset_outputs: tuple[str, ...]
    stored_types: tuple[type, ...]  # every dataclass type its stages store (the graph's `stored_types`)
    dataset_steps: tuple[DatasetStep, ...] = ()
    intermediates: tuple[str, ...] = ()  # stored outputs deleted once consumed (the graph's `intermediates`)

    def graph(self) -> StageGraph:
        """The checked, ordered stage graph."""
        return build_graph(self.stages, external_inputs=[i.name for i in self.inputs], external_outputs=self.sinks,
                           stored_types=self.stored_types, intermediates=self.intermediates)

    def inputs_from(self, source: str) -> tuple[RunInput, ...]:
        return tuple(i for i in self.inputs if i.source == source)

    def step_needed(self, name: str, needed: tuple[str, ...]) -> bool:
        """Whether a run computing the stages `needed` needs the dataset-level step `name` up to date."""
        return any(step.name == name and set(step.consumers) & set(needed) for step in self.dataset_steps)


SHARDS = Layout(
    "shards", STAGES,
    inputs=(RunInput("record", DATASET, per_sample=True), RunInput("scan", DATASET, per_sample=True),
            RunInput("sweeps", DATASET, per_sample=True), RunInput("images", DATASET, per_sample=True),
            RunInput("dataset_info", DATASET), RunInput("segmenter", MODELS), RunInput("teacher", MODELS),
            RunInput("shard_path", OUTPUT)),
    sinks=("shard",), dataset_outputs=("frames",), stored_types=STORED_TYPES, dataset_steps=(CLUSTERS,),
    intermediates=INTERMEDIATES,
)
SCANS = Layout(
    "scans", SCAN_STAGES,
    inputs=(RunInput("record", DATASET, per_sample=True), RunInput("scan", DATASET, per_sample=True),
            RunInput("dataset_info", DATASET), RunInput("shard_path", OUTPUT)),
    sinks=("shard",), dataset_outputs=("frames",), stored_types=(LidarScan, FrameRow), intermediates=("points",),
)
LAYOUTS: tuple[Layout, ...] = (SHARDS, SCANS)


def layout_named(name: str) -> Layout:
    """The layout called `name` ("shards" or "scans")."""
    for layout in LAYOUTS:
        if layout.name == name:
            return layout
    raise StageError(f"unknown layout {name!r}; known layouts: {', '.join(l.name for l in LAYOUTS)}")


def pipeline_graph(layout: str = "shards") -> StageGraph:
    """The checked, ordered graph of the layout "shards" (`STAGES`) or "scans" (`SCAN_STAGES`)."""
    return layout_named(layout).graph()


def stage_names(layout: str = "shards") -> tuple[str, ...]:
    """The stage names in run order (what `--stage` accepts)."""
    return pipeline_graph(layout).names
