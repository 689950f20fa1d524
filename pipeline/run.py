"""`run_preprocess`: the whole pipeline for one dataset, from raw files to validated shards.

Output layout (see `docs/SHARDS.md` for the artifacts the trainer reads):

    OUT/frames.parquet, OUT/manifest.parquet, OUT/shards/shard-NNNNN.zarr   the training contract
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
from typing import Any

import numpy as np

from superflow.schemas.config import save_resolved_config
from superflow.pipeline.dag import ArtifactStore, ExternalInput, RunOptions, RunSummary, make_units, run_pipeline
from superflow.pipeline.dag.lock import output_lock
from superflow.pipeline.dag.manifest import MANIFEST_FILE, read_manifest
from superflow.pipeline.errors import disk_error
from superflow.pipeline.dag.units import WorkUnit, limit_units
from superflow.pipeline.graph import DATASET_STEPS, pipeline_graph
from superflow.pipeline.stages.clusters import prepare_clusters
from superflow.pipeline.settings import PipelineConfig
from superflow.pipeline.sources import DatasetSource, ModelFiles, ShardPaths, superpixel_model_files, teacher_files
from superflow.schemas import CAMERA_CHANNELS, FRAMES, MANIFEST, NUM_CAMERAS, QUARANTINED_PREFIX, shard_relpath, write_table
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


def plan_units(config: PipelineConfig) -> tuple[WorkUnit, ...]:
    """The dataset's work units (time-ordered chunks of scenes), in scene-name order."""
    source = DatasetSource(config.dataset, config.sweeps.num_sweeps)
    scenes = source.reader().scenes()
    if config.dataset.scenes:
        wanted = set(config.dataset.scenes)
        scenes = tuple(s for s in scenes if s.name in wanted)
    return make_units(((s.name, s.sample_tokens) for s in scenes), max_samples=config.units.max_samples)


def preflight(config: PipelineConfig) -> None:
    """Refuse, before any work, what would otherwise quarantine every sample one by one.

    Raises:
        ConfigError: the cameras are not the six of the shard schema, or the teacher or superpixel
            model file does not exist.
    """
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
    preflight(config)
    out = Path(out).absolute()
    try:
        with output_lock(out):
            remove_interrupted_writes(out)
            return _run_locked(config, out, options)
    except OSError as exc:
        logger.debug("OSError under %s", out, exc_info=True)
        raise disk_error(exc, f"writing the output folder {out}") from None


def remove_interrupted_writes(out: Path) -> int:
    """Delete the hidden temporaries a killed run left in OUT and OUT/shards. Only with the lock held."""
    removed = 0
    for folder in (out, out / SHARDS_DIR):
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


def _run_locked(config: PipelineConfig, out: Path, options: RunOptions) -> PreprocessResult:
    save_resolved_config(config, out / "config.yaml")
    units = plan_units(config)
    externals, shards = run_externals(config, out, units, fit_clusters=_step_needed("clusters", options))
    summary = run_pipeline(pipeline_graph(), units, config=config, out_dir=out / WORK_DIR,
                           externals=externals, options=options, report_manifest=out / MANIFEST_FILE)
    selected = limit_units(units, options.limit)
    frames_written = write_frames(config, out, selected, dict(shards.paths))
    return PreprocessResult(summary=summary, out=out, frames_written=frames_written)


def run_externals(config: PipelineConfig, out: Path, units: tuple[WorkUnit, ...], *,
                  fit_clusters: bool = False) -> tuple[dict[str, ExternalInput], ShardPaths]:
    """The graph's external inputs for a run into `out` (also what `validate` recomputes
    fingerprints with), and where each unit's shard goes. With `fit_clusters` the dataset-level
    `clusters` step is brought up to date first (a run does; `validate` only reads its recipe)."""
    source = DatasetSource(config.dataset, config.sweeps.num_sweeps)
    shards = ShardPaths(str(out), tuple((u.unit_id, shard_relpath(i)) for i, u in enumerate(units)))
    externals = {
        "dataset": ExternalInput(load=source.load, fingerprint=source.fingerprint),
        "shard_path": ExternalInput(load=shards.load, fingerprint=shards.fingerprint),
        "clusters": prepare_clusters(config, out, units, dataset_salt=source.salt(), fit=fit_clusters),
        "superpixel_model": _model_input(superpixel_model_files(config)),
        "teacher_weights": _model_input(teacher_files(config)),
    }
    return externals, shards


def _model_input(files: ModelFiles) -> ExternalInput:
    return ExternalInput(load=files.load, fingerprint=files.fingerprint)


def _step_needed(name: str, options: RunOptions) -> bool:
    """Whether the run's stage selection needs a consumer of the dataset-level step `name`."""
    step = next(s for s in DATASET_STEPS if s.name == name)
    needed = pipeline_graph().select(stage=options.stage, from_stage=options.from_stage, to_stage=options.to_stage).needed
    return any(c in needed for c in step.consumers)


def write_frames(config: PipelineConfig, out: Path, units: tuple[WorkUnit, ...], shard_of: dict[str, str]) -> bool:
    """Merge the units' frame rows (and a row per quarantined sample) into frames.parquet and the
    engine's per-stage records into manifest.parquet. Returns False when `write` has not run yet."""
    store = ArtifactStore(out / WORK_DIR)
    engine_manifest = read_manifest(out / WORK_DIR / MANIFEST_FILE).to_pylist()
    reasons: dict[str, str] = {}
    for row in engine_manifest:
        if row["status"] == "quarantined" and row["sample_token"] not in reasons:
            # The stage wrappers already start their reasons with the stage name; do not repeat it.
            reason = row["reason"] or ""
            reasons[row["sample_token"]] = reason if reason.startswith(f"{row['stage']}:") else f"{row['stage']}: {reason}"
    rows: list[dict[str, Any]] = []
    for unit in units:
        sidecar = store.read_sidecar("write", unit.unit_id)
        if sidecar is None:
            logger.info("stage write has not run for unit %s: frames.parquet not written", unit.unit_id)
            return False
        # A unit whose samples were all quarantined upstream stores no write output: its rows are all
        # quarantined ones, and the other units' frames must still be written.
        written = store.read_outputs("write", unit.unit_id)["frames"] if sidecar.has_data else []
        by_token = {r["sample_token"]: r for r in written}
        for token in unit.samples:
            rows.append(by_token[token] if token in by_token else _quarantined_row(config, unit, token, reasons))
    columns = {c.name: [r[c.name] for r in rows] for c in FRAMES.columns}
    columns["global_from_lidar"] = np.asarray(columns["global_from_lidar"], dtype=np.float64).reshape(len(rows), 16)
    write_table(out / "frames.parquet", FRAMES, columns)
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


def _quarantined_row(config: PipelineConfig, unit: WorkUnit, token: str, reasons: dict[str, str]) -> dict[str, Any]:
    reason = reasons.get(token, "skipped: an upstream stage quarantined it")
    return {
        "sample_token": token, "scene_token": "", "scene_name": unit.scene,
        "dataset": f"{config.dataset.name}/{config.dataset.version}", "timestamp_us": 0,
        "shard": "", "index_in_shard": -1, "prev_sample_token": None, "next_sample_token": None,
        "num_points": 0, "num_dense_points": 0, "num_superpixels": 0,
        "global_from_lidar": np.eye(4).reshape(16).tolist(), "superpixel_backend": config.superpixels.backend,
        "teacher": "", "status": QUARANTINED_PREFIX + reason.replace("\n", " "),
    }
