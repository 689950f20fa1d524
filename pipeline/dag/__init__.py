"""A small stage-graph engine: named, versioned pure stages per work unit, fingerprinted outputs,
dask execution, quarantine of bad samples, resumable runs. It knows nothing about any dataset.

The whole public API::

    Stage, StageContext, StageResult        what a stage is, sees and returns      (stage.py)
    WorkUnit, make_units, chunk_scene       the per-scene chunks every stage runs on (units.py)
    build_graph, StageGraph                 ordering and checks                     (graph.py)
    ExternalInput, ExternalOutput           inputs no stage produces, outputs that leave the store (plan.py)
    DatasetOutput                           an output of the whole run, written once the graph ran (plan.py)
    sample_stage, unit_stage                typed stage cores as Stages                (typed.py)
    run_pipeline, RunOptions, RunSummary    one call that runs it all              (engine.py)
    ArtifactStore, read_manifest            reading results back                    (store.py, manifest.py)

A graph's `intermediates` (stored outputs that only feed later stages) are released unit by unit once
every stage reading them is done, unless `RunOptions.keep_intermediates` (release.py).
"""

from superflow.pipeline.dag.engine import RunOptions, run_pipeline
from superflow.pipeline.dag.graph import Selection, StageGraph, build_graph
from superflow.pipeline.dag.manifest import MANIFEST_FILE, MANIFEST_SCHEMA, read_manifest
from superflow.pipeline.dag.plan import DatasetOutput, ExternalInput, ExternalOutput, Plan, make_plan
from superflow.pipeline.dag.stage import STATUS_OK, STATUS_QUARANTINED, STATUS_SKIPPED, Stage, StageContext, StageResult
from superflow.pipeline.dag.store import ArtifactStore, SampleState, Sidecar
from superflow.pipeline.dag.typed import sample_stage, unit_stage
from superflow.pipeline.dag.summary import QuarantinedSample, RunSummary, StageSummary
from superflow.pipeline.dag.units import WorkUnit, chunk_scene, limit_units, make_units

__all__ = [
    "MANIFEST_FILE",
    "MANIFEST_SCHEMA",
    "STATUS_OK",
    "STATUS_QUARANTINED",
    "STATUS_SKIPPED",
    "ArtifactStore",
    "DatasetOutput",
    "ExternalInput",
    "ExternalOutput",
    "Plan",
    "QuarantinedSample",
    "RunOptions",
    "RunSummary",
    "SampleState",
    "Selection",
    "Sidecar",
    "Stage",
    "StageContext",
    "StageGraph",
    "StageResult",
    "StageSummary",
    "WorkUnit",
    "build_graph",
    "chunk_scene",
    "limit_units",
    "make_plan",
    "make_units",
    "read_manifest",
    "sample_stage",
    "unit_stage",
    "run_pipeline",
]
