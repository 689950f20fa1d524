"""The pipeline half of `make demo`: generate the default synthetic world, read it back through our
nuScenes reader, preprocess it into shards (as `--dataset synthetic`, so every superpixel backend,
`synthetic_gt` included, runs on it) and validate them."""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.datasets.nuscenes.io import read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.labels import CLASS_NAMES_16
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader
from superflow.pipeline.run.preprocess import PreprocessResult, run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.schemas.config import resolve_config
from superflow.synth.config import SynthConfig
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC
from superflow.synth.generate import generate_world

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoPaths:
    """Where the demo writes: the world (a nuScenes dataroot) and the shards."""

    world: Path
    shards: Path

    @staticmethod
    def under(workdir: Path) -> DemoPaths:
        return DemoPaths(world=workdir / "world", shards=workdir / "shards")


def describe_dataset(dataroot: Path, version: str, *, max_keyframes: int = 3) -> str:
    """A short summary of a nuScenes-format dataset, read through our adapter (not the devkit)."""
    reader = NuScenesReader(dataroot, version, n_sweeps=2)
    scenes = reader.scenes()
    lines = [f"dataset {dataroot} ({version}): {len(scenes)} scene(s), "
             f"{sum(len(s.sample_tokens) for s in scenes)} keyframes"]
    labels: Counter[int] = Counter()
    for i, record in enumerate(reader.keyframes()):
        if i >= max_keyframes:
            break
        cloud = read_points(record.lidar_path)
        if record.lidarseg_path is not None:
            labels.update(reader.labels16(read_lidarseg(record.lidarseg_path, cloud.shape[0])).tolist())
        cams = ", ".join(f"{c.channel} {c.width}x{c.height} dt={(c.timestamp_us - record.timestamp_us) / 1e3:+.0f}ms"
                         for c in record.cameras)
        lines.append(f"  {record.scene_name} t={record.timestamp_us} {cloud.shape[0]} points, "
                     f"{len(record.sweeps)} sweeps (lags {[round(s.time_lag_s, 3) for s in record.sweeps]} s)")
        lines.append(f"    cameras: {cams}")
    total = max(1, sum(labels.values()))
    top = ", ".join(f"{CLASS_NAMES_16[k]} {v / total:.0%}" for k, v in labels.most_common(8))
    lines.append(f"  labels of the first keyframes: {top}")
    return "\n".join(lines)


def run_pipeline_demo(workdir: Path, *, synth: SynthConfig | None = None, workers: int = 2,
                      progress: bool = True, superpixels: str | None = None,
                      overrides: tuple[str, ...] = ()) -> tuple[str, PreprocessResult]:
    """Generate (or reuse) the default world under `workdir`, summarise it, and preprocess it.

    `superpixels` names the superpixel backend (None: the pipeline default); the trainer half of
    `make demo` passes "synthetic_gt", semantic superpixels the temporal losses can train on, or
    "feature_clusters", the label-free ones (k-means on the demo teacher's patch features).
    `overrides` are `key=value` pipeline settings applied last (e.g. superpixels.feature_clusters.k=24).
    """
    paths = DemoPaths.under(Path(workdir))
    config = synth or SynthConfig(out=paths.world, skip_existing=True)
    # The settings first: a bad override is refused before minutes of world generation.
    base = (f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={paths.world}", f"dataset.version={config.version}")
    backend = (f"superpixels.backend={superpixels}",) if superpixels is not None else ()
    pipeline_config = resolve_config(PipelineConfig, None, base + backend + tuple(overrides))
    summary = generate_world(config)
    logger.info("world ready in %.1f s", summary.seconds)
    text = describe_dataset(paths.world, config.version)
    result = run_preprocess(pipeline_config, paths.shards, RunOptions(workers=workers, progress=progress),
                            adapters=ALL_ADAPTERS)
    return text, result
