"""`write_scans`: labelled, camera-free scans of a dataset, through the one engine (`run_preprocess`
with `output.layout=scans`). What the `superflow-pipeline scans` alias calls.

Output layout (docs/SHARDS.md):
    OUT/frames.parquet            superflow.frames, one row per scan (num_dense_points = num_superpixels
                                  = 0, superpixel_backend = teacher = "")
    OUT/scans/scan-NNNNN.zarr     superflow.scans groups, one per work unit (a time-ordered chunk of at
                                  most `units.max_scans` scans of one scene)
    OUT/config.yaml, OUT/manifest.parquet, OUT/work/   as for training shards: resumable, fingerprinted

A bad scan is quarantined (frames.parquet says why; the trainer skips it); `strict` stops at the first.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry
from superflow.pipeline.run.preprocess import PreprocessResult, run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError

NUSCENES_DEFAULT_VERSION = "v1.0-trainval"


def scans_config(dataset: str, dataroot: Path | str, *, version: str | None = None, split: str | None = None,
                 max_scans_per_shard: int = 200, overrides: tuple[str, ...] = ()) -> PipelineConfig:
    """The pipeline config of a scans run (ConfigError for a version given to SemanticKITTI)."""
    if dataset == "semantickitti" and version is not None:
        raise ConfigError(f"SemanticKITTI has no versions; drop --version (got {version!r})")
    keys = (f"dataset.name={dataset}", f"dataset.dataroot={Path(dataroot).absolute()}",
            f"dataset.version={version or NUSCENES_DEFAULT_VERSION}", f"dataset.split={split or ''}",
            "output.layout=scans", f"units.max_scans={max_scans_per_shard}")
    return resolve_config(PipelineConfig, None, keys + tuple(overrides))


def write_scans(dataset: str, dataroot: Path | str, out: Path | str, *, version: str | None = None,
                split: str | None = None, max_scans_per_shard: int = 200,
                options: RunOptions = RunOptions(progress=False),
                adapters: Sequence[AdapterEntry] = ADAPTERS) -> PreprocessResult:
    """Write every selected scan of a dataset (one of `adapters`) as `superflow.scans` groups plus
    frames.parquet under `out`."""
    config = scans_config(dataset, dataroot, version=version, split=split, max_scans_per_shard=max_scans_per_shard)
    return run_preprocess(config, out, options, adapters=adapters)
