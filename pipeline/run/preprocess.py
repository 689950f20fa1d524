"""`run_preprocess`: the whole pipeline for one dataset, from raw files to validated shards.

Output layout (see `docs/SHARDS.md` for the artifacts the trainer reads):

    OUT/frames.parquet, OUT/manifest.parquet, OUT/shards/shard-NNNNN.zarr   the training contract
    OUT/scans/scan-NNNNN.zarr                                                (layout scans: camera-free)
    OUT/config.yaml                                                          the resolved config
    OUT/clusters/clusters.npz                                                feature_clusters k-means (dataset-level step)
    OUT/work/stages/<stage>/<unit>.{npz,json}                                per-stage outputs + sidecars

The work folder is what makes a run resumable: kill it at any moment, run it again, and only
unfinished (stage, unit) pairs are recomputed.
"""

from __future__ import annotations

import logging
import shutil
from dataclasses import dataclass
from pathlib import Path

from superflow.schemas.config import save_resolved_config
from superflow.pipeline.dag import ArtifactStore, ExternalInput, ExternalOutput, RunOptions, RunSummary, make_units, run_pipeline
from superflow.pipeline.dag.lock import output_lock
from superflow.pipeline.dag.manifest import MANIFEST_FILE, read_manifest
from superflow.pipeline.base.errors import DatasetError, disk_error
from superflow.pipeline.dag.units import WorkUnit, limit_units
from superflow.pipeline.run.graph import DATASET_STEPS, WORKER_IMPORTS, pipeline_graph
from superflow.pipeline.run.clusters import prepare_clusters
from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.pipeline.run.dataset_inputs import DatasetInputs
from superflow.pipeline.run.model_inputs import ModelInputs
from superflow.pipeline.run.settings import PipelineConfig
from superflow.schemas.packing import GroupContent
from superflow.pipeline.superpixels.settings import reads_truth
from superflow.schemas import (
    CAMERA_CHANNELS,
    FRAMES,
    MANIFEST,
    NUM_CAMERAS,
    SCANS_DIR,
    FrameRow,
    frames_columns,
    scans_relpath,
    shard_relpath,
    spec_by_id,
    write_group,
    write_table,
)
from superflow.schemas.atomic import stale_temporaries
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

WORK_DIR = "work"
SHARDS_DIR = "shards"


@dataclass(frozen=True)
class PreprocessResult:
    """What a run did: the engine's summary and where the training contract was written."""

    summary: RunSummary
    out: Path
    frames_written: bool


def open_dataset(config: PipelineConfig, *, truth: bool | None = None) -> DatasetInputs:
    """The run's dataset input side (`truth`: read the cameras' annotation maps; default: when the
    superpixel backend reads them)."""
    return DatasetInputs(config.dataset, config.sweeps.num_sweeps,
                         truth=reads_truth(config.superpixels) if truth is None else truth)


def resolve_layout(config: PipelineConfig, adapter: DatasetAdapter | None = None) -> str:
    """"shards" or "scans": `output.layout`, or for "auto" shards exactly when the dataset has cameras.

    Raises:
        ConfigError: training shards asked of a camera-free dataset.
    """
    adapter = adapter or open_dataset(config).adapter()
    layout = config.output.layout
    if layout == "auto":
        return "shards" if adapter.has_cameras else "scans"
    if layout == "shards" and not adapter.has_cameras:
        raise ConfigError(f"dataset {config.dataset.name!r} has no cameras, so it cannot make training shards; "
                          "use output.layout=scans (labelled scans for downstream training and evaluation)")
    return layout


def plan_units(config: PipelineConfig, layout: str | None = None) -> tuple[WorkUnit, ...]:
    """The dataset's work units (time-ordered chunks of scenes), in scene-name order."""
    adapter = open_dataset(config).adapter()
    layout = layout or resolve_layout(config, adapter)
    size = config.units.max_scans if layout == "scans" else config.units.max_samples
    return make_units(((s.name, s.sample_tokens) for s in adapter.scenes()), max_samples=size)


def preflight(config: PipelineConfig, layout: str) -> None:
    """Refuse, before any work, what would otherwise quarantine every sample one by one.

    Raises:
        ConfigError: the cameras are not the six of the shard schema, or the teacher or superpixel
            model file does not exist.
    """
    if layout == "scans":
        return
    if len(config.dataset.cameras) != NUM_CAMERAS or set(config.dataset.cameras) != set(CAMERA_CHANNELS):
        raise ConfigError(f"dataset.cameras must list the {NUM_CAMERAS} cameras of the shard schema "
                          f"{list(CAMERA_CHANNELS)} (any order), got {list(config.dataset.cameras)}")
    teacher = config.features.teacher
    if teacher.name != "demo" and (not teacher.checkpoint or not Path(teacher.checkpoint).is_file()):
        raise ConfigError(f"features.teacher.checkpoint={teacher.checkpoint!r} is not a file: teacher "
                          f"{teacher.name!r} needs its released weights (nothing is downloaded); "
                          "or use features.teacher.name=demo for a labelled random-init run")
    onnx = config.superpixels.onnx
    if config.superpixels.backend == "onnx" and (onnx is None or not Path(onnx.model_path).is_file()):
        raise ConfigError("superpixels.backend=onnx needs superpixels.onnx.model_path=<an existing .onnx file>")


def run_preprocess(config: PipelineConfig, out: str | Path, options: RunOptions = RunOptions()) -> PreprocessResult:
    """Bring every selected stage up to date, then write frames.parquet and manifest.parquet.

    Holds `OUT/.lock` for the whole run (OutputLockedError naming the owner if another run has it).

    Raises:
        DiskError: the output folder cannot be written (read-only, full, no permission): one line.
    """
    layout = resolve_layout(config)
    preflight(config, layout)
    out = Path(out).absolute()
    try:
        with output_lock(out):
            remove_interrupted_writes(out)
            return _run_locked(config, out, options, layout)
    except OSError as exc:
        logger.debug("OSError under %s", out, exc_info=True)
        raise disk_error(exc, f"writing the output folder {out}") from None


def remove_stale_groups(out: Path, current: set[str]) -> int:
    """Delete the groups under OUT/shards and OUT/scans that no unit of this run writes: an earlier run
    over more scenes (or another split) left them, and frames.parquet no longer lists them."""
    removed = 0
    for folder in (SHARDS_DIR, SCANS_DIR):
        for path in sorted((out / folder).glob("*.zarr")) if (out / folder).is_dir() else ():
            if f"{folder}/{path.name}" not in current and path.is_dir():
                logger.info("removing %s, left by an earlier run", path)
                shutil.rmtree(path)
                removed += 1
    return removed


def remove_interrupted_writes(out: Path) -> int:
    """Delete the hidden temporaries a killed run left in OUT and OUT/shards. Only with the lock held."""
    removed = 0
    for folder in (out, out / SHARDS_DIR, out / SCANS_DIR):
        if folder.is_dir():
            for path in stale_temporaries(folder):
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                else:
                    path.unlink(missing_ok=True)
                removed += 1
    if removed:
        logger.info("removed %d temporaries left by an interrupted run in %s", removed, out)
    return removed


def _run_locked(config: PipelineConfig, out: Path, options: RunOptions, layout: str) -> PreprocessResult:
    units = plan_units(config, layout)
    if not units:
        raise DatasetError(f"{config.dataset.dataroot}: no samples to write for dataset {config.dataset.name!r} "
                           f"(scenes {list(config.dataset.scenes) or 'all'}, split {config.dataset.split or 'all'}); "
                           "check dataset.scenes and dataset.split")
    save_resolved_config(config, out / "config.yaml")
    externals, shards = run_externals(config, out, units, layout=layout, fit_clusters=_step_needed("clusters", options, layout))
    summary = run_pipeline(pipeline_graph(layout), units, config=config, out_dir=out / WORK_DIR, externals=externals,
                           sinks={"shard": ExternalOutput(write=GroupSink(str(out)).write)},
                           preload=WORKER_IMPORTS if layout == "shards" else (), options=options,
                           report_manifest=out / MANIFEST_FILE)
    selected = limit_units(units, options.limit)
    frames_written = write_frames(config, out, selected, dict(shards.paths))
    if frames_written and options.limit is None:
        remove_stale_groups(out, {p for _, p in shards.paths})
    return PreprocessResult(summary=summary, out=out, frames_written=frames_written)


def run_externals(config: PipelineConfig, out: Path, units: tuple[WorkUnit, ...], *, layout: str = "shards",
                  fit_clusters: bool = False) -> tuple[dict[str, ExternalInput], ShardPaths]:
    """The graph's inputs for a run into `out` (also what `validate` recomputes fingerprints with),
    and where each unit's group goes. With `fit_clusters` the dataset-level `clusters` step is brought
    up to date first (a run does; `validate` only reads its recipe)."""
    dataset = open_dataset(config)
    relpath = scans_relpath if layout == "scans" else shard_relpath
    shards = ShardPaths(tuple((u.unit_id, relpath(i)) for i, u in enumerate(units)))
    externals = dataset.externals()
    externals["shard_path"] = ExternalInput(load=shards.load, fingerprint=shards.fingerprint)
    if layout == "scans":
        externals["dataset_info"] = ExternalInput(load=dataset.info, fingerprint=dataset.info_fingerprint)
        return {name: externals[name] for name in ("record", "scan", "dataset_info", "shard_path")}, shards
    recipe = prepare_clusters(config, out, units, dataset, fit=fit_clusters)
    models = ModelInputs(config.superpixels, config.features.teacher, recipe.path, recipe.recipe)
    externals.update(models.externals())
    return externals, shards


def _step_needed(name: str, options: RunOptions, layout: str) -> bool:
    """Whether the run's stage selection needs a consumer of the dataset-level step `name`."""
    if layout == "scans":
        return False
    step = next(s for s in DATASET_STEPS if s.name == name)
    needed = pipeline_graph().select(stage=options.stage, from_stage=options.from_stage, to_stage=options.to_stage).needed
    return any(c in needed for c in step.consumers)


def write_frames(config: PipelineConfig, out: Path, units: tuple[WorkUnit, ...], shard_of: dict[str, str]) -> bool:
    """Merge the units' frame rows (and a row per quarantined sample) into frames.parquet and the
    engine's per-stage records into manifest.parquet. Returns False when `write` has not run yet."""
    store = ArtifactStore(out / WORK_DIR)
    scans = any(p.startswith(SCANS_DIR) for p in shard_of.values())
    dataset_name = open_dataset(config).adapter().name if scans else f"{config.dataset.name}/{config.dataset.version}"
    backend = "" if scans else config.superpixels.backend
    engine_manifest = read_manifest(out / WORK_DIR / MANIFEST_FILE).to_pylist()
    reasons: dict[str, str] = {}
    for row in engine_manifest:
        if row["status"] == "quarantined" and row["sample_token"] not in reasons:
            # The typed stages already start their reasons with the stage name; do not repeat it.
            reason = row["reason"] or ""
            reasons[row["sample_token"]] = reason if reason.startswith(f"{row['stage']}:") else f"{row['stage']}: {reason}"
    rows: list[FrameRow] = []
    for unit in units:
        sidecar = store.read_sidecar("write", unit.unit_id)
        if sidecar is None:
            logger.info("stage write has not run for unit %s: frames.parquet not written", unit.unit_id)
            return False
        # A unit whose samples were all quarantined upstream stores no write output: its rows are all
        # quarantined ones, and the other units' frames must still be written.
        written = store.read_outputs("write", unit.unit_id)["frames"] if sidecar.has_data else []
        by_token = {r.sample_token: r for r in written}
        for token in unit.samples:
            if token in by_token:
                rows.append(by_token[token])
            else:
                reason = reasons.get(token, "skipped: an upstream stage quarantined it")
                rows.append(FrameRow.quarantined(token, reason, dataset=dataset_name, scene_name=unit.scene,
                                                 superpixel_backend=backend))
    write_table(out / "frames.parquet", FRAMES, frames_columns(rows))
    manifest = {
        "sample_token": [r["sample_token"] for r in engine_manifest],
        "stage": [r["stage"] for r in engine_manifest],
        "fingerprint": [r["fingerprint"] for r in engine_manifest],
        "status": ["ok" if r["status"] == "ok" else "quarantined" for r in engine_manifest],
        "reason": [r["reason"] if r["status"] != "ok" else None for r in engine_manifest],
        "shard": [shard_of.get(r["unit"]) if r["stage"] == "write" and r["status"] == "ok" else None
                  for r in engine_manifest],
    }
    write_table(out / "manifest.parquet", MANIFEST, manifest)
    return True


@dataclass(frozen=True)
class ShardPaths:
    """Where each unit's group goes: `load(unit) -> "shards/shard-00003.zarr"` (relative to OUT).

    Groups are numbered by unit order over the whole dataset, so `--limit` keeps the names stable.
    The fingerprint is the relative path: moving the output folder invalidates nothing.
    """

    paths: tuple[tuple[str, str], ...]  # (unit_id, relative path)

    def load(self, unit: WorkUnit) -> str:
        return dict(self.paths)[unit.unit_id]

    def fingerprint(self, unit: WorkUnit) -> str:
        return dict(self.paths)[unit.unit_id]


@dataclass(frozen=True)
class GroupSink:
    """Writes the "shard" output, a `GroupContent`, under the output root (atomically, by its spec)."""

    root: str

    def write(self, unit: WorkUnit, content: GroupContent | None) -> None:
        if content is not None:
            write_group(Path(self.root) / content.path, spec_by_id(content.spec_id), content.arrays, content.attrs)
