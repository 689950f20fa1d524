"""`run_preprocess`: the whole pipeline for one dataset, from raw files to validated shards.

Output layout (see `docs/SHARDS.md` for the artifacts the trainer reads):

    OUT/frames.parquet, OUT/manifest.parquet, OUT/shards/shard-NNNNN.zarr   the training contract
    OUT/scans/scan-NNNNN.zarr                                                (layout scans: camera-free)
    OUT/config.yaml                                                          the resolved config
    OUT/work/stages/<stage>/<unit>.{npz,json}                                per-stage outputs + sidecars
    OUT/work/stages/clusters/dataset.{npz,json}                              feature_clusters k-means (dataset-level step)
    OUT/work/layout.json                                                     which layout OUT holds
    OUT/work/groups.json                                                     the groups the project wrote

Every stored stage output but `write`'s frame rows is an intermediate (`graph.INTERMEDIATES`): a unit's
are deleted once every stage reading them is done, its shard written and verified (the sidecars stay and
name them released: `superflow.pipeline.dag.release`), unless `RunOptions.keep_intermediates`
(`run --keep-intermediates`); `clean-work` (`clean_work.py`) does the same to an existing work folder.

The work folder is what makes a run resumable: kill it at any moment, run it again, and only
unfinished (stage, unit) pairs are recomputed; a deleted output (a group, a stored stage output) is
rebuilt by the same command. What may be written into OUT and removed from it: `out_folder.py`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import DatasetError, StageError, disk_error
from superflow.pipeline.dag import (
    ArtifactStore,
    DatasetOutput,
    ExternalInput,
    ExternalOutput,
    RunOptions,
    RunSummary,
    make_units,
    run_pipeline,
)
from superflow.pipeline.dag.lock import output_lock
from superflow.pipeline.dag.manifest import MANIFEST_FILE
from superflow.pipeline.dag.units import WorkUnit
from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry, adapter_entry
from superflow.pipeline.run.clusters import ClustersRecipe, prepare_clusters
from superflow.pipeline.run.dataset_inputs import DatasetInputs
from superflow.pipeline.run.graph import CLUSTERS, DATASET, MODELS, OUTPUT, WORKER_IMPORTS, Layout, layout_named
from superflow.pipeline.run.model_inputs import ModelInputs
from superflow.pipeline.run.out_folder import (  # WORK_DIR is imported from here by the tools too
    WORK_DIR,
    check_layout,
    check_out_folder,
    record_written_groups,
    remove_interrupted_writes,
    remove_stale_groups,
)
from superflow.pipeline.run.outputs import FRAMES_OUTPUT, SHARD, FramesTables, GroupSink, ShardPaths, refuse_link
from superflow.pipeline.run.settings import PipelineConfig
from superflow.pipeline.superpixels.settings import reads_truth
from superflow.pipeline.teachers.inputs import check_teacher_inputs
from superflow.schemas.config import save_resolved_config
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)



@dataclass(frozen=True)
class PreprocessResult:
    """What a run did: the engine's summary, where the training contract was written, and how many samples
    the scans layout left out for having no labels (`scans_selection`)."""

    summary: RunSummary
    out: Path
    frames_written: bool
    unlabelled_skipped: int = 0


def open_dataset(config: PipelineConfig, adapters: Sequence[AdapterEntry] = ADAPTERS, *,
                 truth: bool | None = None) -> DatasetInputs:
    """The run's dataset input side: the entry of `dataset.name` among `adapters` (ConfigError for an
    unknown name), `truth`: read the cameras' annotation maps (default: when the superpixel backend
    reads them)."""
    return DatasetInputs(config.dataset, config.sweeps.num_sweeps, adapter_entry(config.dataset.name, adapters),
                         truth=reads_truth(config.superpixels) if truth is None else truth, known=tuple(adapters))


def resolve_layout(config: PipelineConfig, dataset: DatasetInputs) -> str:
    """"shards" or "scans": `output.layout`, or for "auto" shards exactly when the dataset has cameras.

    Raises:
        ConfigError: training shards asked of a camera-free dataset.
    """
    adapter = dataset.adapter()
    layout = config.output.layout
    if layout == "auto":
        return "shards" if adapter.has_cameras else "scans"
    if layout == "shards" and not adapter.has_cameras:
        raise ConfigError(f"dataset {config.dataset.name!r} has no cameras, so it cannot make training shards; "
                          "use output.layout=scans (labelled scans for downstream training and evaluation)")
    return layout


def scans_selection(adapter: DatasetAdapter) -> tuple[list[tuple[str, tuple[str, ...]]], int]:
    """The (scene, tokens) a scans run writes, and how many samples it skips: all of them, unless the
    adapter says which have labels (`LabelledSubsetAdapter`), then only those (downstream needs labels)."""
    scenes = [(s.name, s.sample_tokens) for s in adapter.scenes()]
    has_labels = getattr(adapter, "has_labels", None)
    if has_labels is None:
        return scenes, 0
    kept = [(name, tuple(t for t in tokens if has_labels(t))) for name, tokens in scenes]
    skipped = sum(len(t) for _, t in scenes) - sum(len(t) for _, t in kept)
    if skipped:
        logger.info("%s: %d of %d samples have no labels; the scans layout skips them", adapter.name, skipped,
                    sum(len(t) for _, t in scenes))
    return [(name, tokens) for name, tokens in kept if tokens], skipped


def plan_units(config: PipelineConfig, dataset: DatasetInputs, layout: str | None = None) -> tuple[WorkUnit, ...]:
    """The dataset's work units (time-ordered chunks of scenes), in scene-name order; for the scans layout,
    of the labelled samples only (`scans_selection`)."""
    adapter = dataset.adapter()
    layout = layout or resolve_layout(config, dataset)
    if layout == "scans":
        return make_units(scans_selection(adapter)[0], max_samples=config.units.max_scans)
    return make_units(((s.name, s.sample_tokens) for s in adapter.scenes()), max_samples=config.units.max_samples)


def resolve_cameras(config: PipelineConfig, dataset: DatasetInputs) -> tuple[PipelineConfig, DatasetInputs]:
    """The config and input side with `dataset.cameras` filled in: left empty, it is the dataset's own
    cameras in its order (`CameraAdapter.camera_channels`: nuScenes' six, Waymo's five), which the run's
    config.yaml then records. The returned input side keeps the adapter `dataset` already opened."""
    channels = tuple(getattr(dataset.adapter(), "camera_channels", ()))
    if config.dataset.cameras or not channels:
        return config, dataset
    resolved = dataclasses.replace(config.dataset, cameras=channels)
    return dataclasses.replace(config, dataset=resolved), dataclasses.replace(dataset, dataset=resolved,
                                                                                _opened=dataset._opened)


def open_run_dataset(config: PipelineConfig, adapters: Sequence[AdapterEntry] = ADAPTERS) -> tuple[PipelineConfig, DatasetInputs]:
    """`open_dataset`, then `resolve_cameras`: the config a run plans with and its input side."""
    return resolve_cameras(config, open_dataset(config, adapters))


def preflight(config: PipelineConfig, layout: str, dataset: DatasetInputs) -> None:
    """Refuse, before any work, what would otherwise quarantine every sample one by one.

    Raises:
        ConfigError: `dataset.cameras` is empty, repeats a camera or names one the dataset does not have,
            or the teacher or superpixel model file does not exist.
    """
    if layout == "scans":
        return
    cameras = config.dataset.cameras
    known = tuple(getattr(dataset.adapter(), "camera_channels", cameras))
    if not cameras:
        raise ConfigError(f"dataset {config.dataset.name!r} names no cameras (its adapter has no camera_channels): "
                          "list the channels its records carry in dataset.cameras=[...]")
    unknown = [c for c in cameras if c not in known]
    if len(set(cameras)) != len(cameras) or unknown:
        raise ConfigError(f"dataset.cameras must name distinct cameras of the dataset {list(known)} (or be left "
                          f"empty for all of them), got {list(cameras)}")
    check_teacher_inputs(config.features.teacher)
    onnx = config.superpixels.onnx
    if config.superpixels.backend == "onnx" and (onnx is None or not Path(onnx.model_path).is_file()):
        raise ConfigError("superpixels.backend=onnx needs superpixels.onnx.model_path=<an existing .onnx file>")


def run_preprocess(config: PipelineConfig, out: str | Path, options: RunOptions = RunOptions(), *,
                   adapters: Sequence[AdapterEntry] = ADAPTERS) -> PreprocessResult:
    """Bring every selected stage up to date, then write frames.parquet and manifest.parquet.

    `adapters` are the datasets `dataset.name` may name (default: the production ones). Holds
    `OUT/.lock` for the whole run (OutputLockedError naming the owner if another run has it).

    Raises:
        DiskError: the output folder cannot be written (read-only, full, no permission): one line.
    """
    config, dataset = open_run_dataset(config, adapters)
    layout = resolve_layout(config, dataset)
    preflight(config, layout, dataset)
    out = Path(out).absolute()
    check_out_folder(out, config.dataset.dataroot)
    try:
        with output_lock(out):
            check_layout(out, layout)
            remove_interrupted_writes(out)
            return _run_locked(config, out, options, dataset, layout)
    except OSError as exc:
        logger.debug("OSError under %s", out, exc_info=True)
        raise disk_error(exc, f"writing the output folder {out}") from None


def _run_locked(config: PipelineConfig, out: Path, options: RunOptions, dataset: DatasetInputs,
                layout: str) -> PreprocessResult:
    units = plan_units(config, dataset, layout)
    if not units:
        raise DatasetError(f"{config.dataset.dataroot}: no samples to write for dataset {config.dataset.name!r} "
                           f"(scenes {list(config.dataset.scenes) or 'all'}, split {config.dataset.split or 'all'}); "
                           "check dataset.scenes and dataset.split")
    save_resolved_config(config, out / "config.yaml")
    spec = layout_named(layout)
    graph = spec.graph()
    needed = graph.select(stage=options.stage, from_stage=options.from_stage, to_stage=options.to_stage).needed
    externals, shards = run_externals(config, out, units, dataset, layout=layout,
                                      fit_clusters=spec.step_needed(CLUSTERS.name, needed))
    for _, relative in shards.paths:  # a link where a group goes: its real reason, before any work
        refuse_link(out / relative, out)
    record_written_groups(out, spec)  # before this run overwrites a sidecar that records a group
    sinks, dataset_outputs = run_outputs(config, out, spec, shards, dataset)
    summary = run_pipeline(graph, units, config=config, out_dir=out / WORK_DIR, externals=externals, sinks=sinks,
                           dataset_outputs=dataset_outputs, preload=WORKER_IMPORTS if spec.inputs_from(MODELS) else (),
                           options=options, report_manifest=out / MANIFEST_FILE)
    frames_written = FRAMES_OUTPUT in summary.dataset_outputs
    if frames_written and options.limit is None:
        remove_stale_groups(out, spec, {p for _, p in shards.paths})
    skipped = scans_selection(dataset.adapter())[1] if layout == "scans" else 0
    return PreprocessResult(summary=summary, out=out, frames_written=frames_written, unlabelled_skipped=skipped)


def run_externals(config: PipelineConfig, out: Path, units: tuple[WorkUnit, ...], dataset: DatasetInputs, *,
                  layout: str = "shards", fit_clusters: bool = False) -> tuple[dict[str, ExternalInput], ShardPaths]:
    """The graph's inputs for a run into `out`, each from the source its layout names (also what
    `validate` recomputes fingerprints with), and where each unit's group goes. With `fit_clusters` the
    dataset-level `clusters` step is brought up to date first (a run does; `validate` only reads its
    recipe)."""
    spec = layout_named(layout)
    shards = ShardPaths.of(units, layout)
    sources: dict[str, Any] = {DATASET: dataset, OUTPUT: shards}
    if spec.inputs_from(MODELS):
        recipe = ClustersRecipe(store=None, recipe="")
        if CLUSTERS in spec.dataset_steps:
            recipe = prepare_clusters(config, ArtifactStore(out / WORK_DIR), units, dataset, fit=fit_clusters)
        sources[MODELS] = ModelInputs(config.superpixels, config.features.teacher, recipe.store, recipe.recipe)
    return {i.name: sources[i.source].external(i.name, per_sample=i.per_sample) for i in spec.inputs}, shards


def run_outputs(config: PipelineConfig, out: Path, layout: Layout, shards: ShardPaths, dataset: DatasetInputs
                ) -> tuple[dict[str, ExternalOutput], dict[str, DatasetOutput]]:
    """The writers of what the layout's graph sends out of the store: its sinks and dataset outputs."""
    backend = config.superpixels.backend if layout.name == "shards" else ""
    tables = FramesTables(str(out), dataset.adapter().name, backend, shards)
    sink = GroupSink(str(out))
    writers = {SHARD: ExternalOutput(write=sink.write, present=sink.present)}
    merged = {FRAMES_OUTPUT: DatasetOutput(output=FRAMES_OUTPUT, write=tables.write)}
    unknown = sorted((set(layout.sinks) - set(writers)) | (set(layout.dataset_outputs) - set(merged)))
    if unknown:
        raise StageError(f"layout {layout.name!r} declares outputs {unknown} that the run has no writer for")
    return {n: writers[n] for n in layout.sinks}, {n: merged[n] for n in layout.dataset_outputs}
