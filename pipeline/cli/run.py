"""The `run` and `scans` commands of `superflow-pipeline` (thin: parse, build the config, call one
library function), over the datasets of the catalog they are built with (`commands.py`)."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import click

from superflow.pipeline.datasets.catalog import AdapterEntry, adapter_names
from superflow.schemas.errors import SuperFlowError


def run_command(adapters: Sequence[AdapterEntry]) -> click.Command:
    """`superflow-pipeline run`: `--dataset` is one of `adapters`."""

    @click.command("run")
    @click.option("--dataset", default="nuscenes", show_default=True, type=click.Choice(adapter_names(adapters)),
                  help="Dataset adapter (semantickitti writes the scans layout; the synthetic world reads as nuscenes, "
                       "or as synthetic with its annotation maps).")
    @click.option("--dataroot", required=True, type=click.Path(exists=True, file_okay=False, resolve_path=True),
                  help="Dataset root folder (saved absolute in OUT/config.yaml, so inspect works from anywhere).")
    @click.option("--version", "version", default="v1.0-trainval", show_default=True,
                  help="Table folder, e.g. v1.0-mini; or a release folder (daps3d: daps-2, synth4d: nuscenes_synth).")
    @click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output folder for shards.")
    @click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False),
                  help="Optional YAML config file (every key: docs/CONFIG.md).")
    @click.option("--stage", help="Run this stage and whatever it needs that is missing or stale.")
    @click.option("--from-stage", help="Run this stage and everything downstream of it.")
    @click.option("--to-stage", help="Run this stage and everything upstream of it.")
    @click.option("--limit", type=click.IntRange(min=1), help="Only the first N keyframes.")
    @click.option("--force", is_flag=True, help="Recompute the selected stages even where up to date.")
    @click.option("--strict", is_flag=True, help="Stop at the first bad sample instead of quarantining it.")
    @click.option("--scheduler", default="processes", show_default=True,
                  help="processes | threads | sync | tcp://HOST:PORT (an existing dask distributed cluster).")
    @click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1), help="Local worker processes.")
    @click.option("--no-progress", is_flag=True, help="No progress bars.")
    @click.option("--keep-intermediates", is_flag=True,
                  help="Keep every stage output in OUT/work (by default a unit's are deleted once its shard is "
                       "written and verified; give this on every run that should keep them).")
    @click.argument("overrides", nargs=-1)
    def run(dataset: str, dataroot: str, version: str, out: Path, config_file: str | None, stage: str | None,
            from_stage: str | None, to_stage: str | None, limit: int | None, force: bool, strict: bool,
            scheduler: str, workers: int, no_progress: bool, keep_intermediates: bool,
            overrides: tuple[str, ...]) -> None:
        """Preprocess a dataset into training shards. OVERRIDES are key=value config settings (e.g.
        calibrate.dt_s=1.0), every key in docs/CONFIG.md."""
        from superflow.pipeline.base.errors import disk_error
        from superflow.pipeline.dag import RunOptions
        from superflow.pipeline.run.preprocess import run_preprocess
        from superflow.pipeline.run.settings import PipelineConfig
        from superflow.schemas.config import resolve_config

        try:
            base = (f"dataset.name={dataset}", f"dataset.dataroot={dataroot}", f"dataset.version={version}")
            config = resolve_config(PipelineConfig, config_file, base + tuple(overrides))
            options = RunOptions(scheduler=scheduler, workers=workers, stage=stage, from_stage=from_stage,
                                 to_stage=to_stage, limit=limit, force=force, strict=strict, progress=not no_progress,
                                 keep_intermediates=keep_intermediates)
            result = run_preprocess(config, out, options, adapters=adapters)
        except SuperFlowError as error:
            raise click.ClickException(str(error)) from error
        except OSError as error:  # the disk, not the data: one line, never a traceback
            raise click.ClickException(str(disk_error(error, f"writing {out}"))) from None
        click.echo(result.summary.format())
        if result.unlabelled_skipped:
            click.echo(f"{result.unlabelled_skipped} sample(s) without labels skipped (the scans layout holds "
                       "labelled samples only)")
        if not result.summary.ok:
            click.echo(f"{len(result.summary.quarantined_samples)} sample(s) quarantined; reasons in "
                       f"{result.summary.manifest}. Repair the inputs named above and run the same command again: the "
                       "fingerprints cover every input file and table row, so only what changed is redone (--force "
                       "is not needed).", err=True)
            sys.exit(1)

    return run


def scans_command(adapters: Sequence[AdapterEntry]) -> click.Command:
    """`superflow-pipeline scans`: `--dataset` is one of `adapters`."""

    @click.command("scans")
    @click.option("--dataset", "dataset", required=True, type=click.Choice(adapter_names(adapters)), help="Dataset adapter.")
    @click.option("--dataroot", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
                  help="Dataset root (SemanticKITTI: the folder holding sequences/ or dataset/sequences/).")
    @click.option("--version", "version", default=None, help="nuScenes table folder [default: v1.0-trainval].")
    @click.option("--split", default=None, type=click.Choice(["train", "valid", "test"]),
                  help="SemanticKITTI official split [default: every sequence present].")
    @click.option("--max-scans-per-shard", default=200, show_default=True, type=click.IntRange(min=1),
                  help="Cap on scans per scans group (units.max_scans).")
    @click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
                  help="Output folder: frames.parquet, scans/scan-NNNNN.zarr, config.yaml.")
    def scans(dataset: str, dataroot: Path, version: str | None, split: str | None, max_scans_per_shard: int,
              out: Path) -> None:
        """Write labelled, camera-free scans for downstream training and evaluation.

        An alias of `superflow-pipeline run --dataset D --dataroot R --out O output.layout=scans`; this alias
        takes only the options below, so use that `run` form for --limit, --force, --strict, --scheduler
        and the other run options.
        """
        from superflow.pipeline.run.scans import write_scans

        try:
            result = write_scans(dataset, dataroot, out, version=version, split=split,
                                 max_scans_per_shard=max_scans_per_shard, adapters=adapters)
        except SuperFlowError as error:
            raise click.ClickException(str(error)) from error
        click.echo(result.summary.format())
        if result.unlabelled_skipped:
            click.echo(f"{result.unlabelled_skipped} sample(s) without labels skipped (the scans layout holds "
                       "labelled samples only)")
        click.echo(f"wrote scans of {dataset} to {out}")

    return scans
