"""The `run`, `inspect` and `validate` commands of `superflow-pipeline` (thin: parse, build the
config, call one library function). Registered on the group in `superflow.pipeline.cli`."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from superflow.pipeline.datasets.catalog import ADAPTER_NAMES
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)


@click.command("run")
@click.option("--dataset", default="nuscenes", show_default=True, type=click.Choice(ADAPTER_NAMES),
              help="Dataset adapter (the synthetic world is nuscenes; semantickitti writes the scans layout).")
@click.option("--dataroot", required=True, type=click.Path(exists=True, file_okay=False, resolve_path=True),
              help="Dataset root folder (saved absolute in OUT/config.yaml, so inspect works from anywhere).")
@click.option("--version", "version", default="v1.0-trainval", show_default=True, help="Table folder, e.g. v1.0-mini.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Output folder for shards.")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False), help="Optional YAML config file (every key: docs/CONFIG.md).")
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
@click.argument("overrides", nargs=-1)
def run(dataset: str, dataroot: str, version: str, out: Path, config_file: str | None, stage: str | None,
        from_stage: str | None, to_stage: str | None, limit: int | None, force: bool, strict: bool,
        scheduler: str, workers: int, no_progress: bool, overrides: tuple[str, ...]) -> None:
    """Preprocess a dataset into training shards. OVERRIDES are key=value config settings (e.g.
    calibrate.dt_s=1.0), every key in docs/CONFIG.md."""
    from superflow.schemas.config import resolve_config
    from superflow.pipeline.dag import RunOptions
    from superflow.pipeline.base.errors import disk_error
    from superflow.pipeline.run.preprocess import run_preprocess
    from superflow.pipeline.run.settings import PipelineConfig

    try:
        base = (f"dataset.name={dataset}", f"dataset.dataroot={dataroot}", f"dataset.version={version}")
        config = resolve_config(PipelineConfig, config_file, base + tuple(overrides))
        options = RunOptions(scheduler=scheduler, workers=workers, stage=stage, from_stage=from_stage,
                             to_stage=to_stage, limit=limit, force=force, strict=strict, progress=not no_progress)
        result = run_preprocess(config, out, options)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    except OSError as error:  # the disk, not the data: one line, never a traceback
        raise click.ClickException(str(disk_error(error, f"writing {out}"))) from None
    click.echo(result.summary.format())
    if not result.summary.ok:
        click.echo(f"{len(result.summary.quarantined_samples)} sample(s) quarantined; reasons in {result.summary.manifest}. "
                   "Repair the inputs named above and run the same command again: the fingerprints cover every "
                   "input file and table row, so only what changed is redone (--force is not needed).", err=True)
        sys.exit(1)


@click.command("inspect")
@click.argument("out", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--sample", help="Sample token to show (default: the first good one).")
@click.option("--png", "png_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Also write a PNG of the sample (superpixels over the six images, points by superpoint).")
def inspect_command(out: Path, sample: str | None, png_dir: Path | None) -> None:
    """Summarise a shard folder and show one sample."""
    from superflow.pipeline.tools.inspect import describe_output

    try:
        click.echo(describe_output(out, sample=sample, png_dir=png_dir))
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error


@click.command("validate")
@click.argument("out", type=click.Path(exists=True, file_okay=False, path_type=Path))
def validate_command(out: Path) -> None:
    """Check every artifact of a shard folder against its schema and against each other."""
    from superflow.pipeline.tools.validate import validate_output

    try:
        report = validate_output(out)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(report.format())
    if not report.ok:
        sys.exit(1)


@click.command("demo")
@click.option("--workdir", default="data/demo", show_default=True, type=click.Path(file_okay=False, path_type=Path),
              help="Where the world and the shards go (reused by later runs).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1), help="Local worker processes.")
@click.option("--superpixels", default=None,
              help="Superpixel backend, e.g. synthetic_gt or feature_clusters (label-free) [default: the pipeline's].")
@click.option("--keyframes", default=None, type=click.IntRange(min=1), help="Keyframes per scene [default: the synth default].")
@click.option("--azimuth-steps", default=None, type=click.IntRange(min=32), help="LiDAR firings per revolution.")
@click.option("--image-size", default=None, help="Camera image size WIDTHxHEIGHT.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="A pipeline setting, e.g. --set superpixels.feature_clusters.k=24 (repeatable).")
def demo_command(workdir: Path, workers: int, superpixels: str | None, keyframes: int | None,
                 azimuth_steps: int | None, image_size: str | None, overrides: tuple[str, ...]) -> None:
    """Generate the default synthetic world, read it back, preprocess it and validate the shards."""
    from superflow.pipeline.demo import DemoPaths, run_pipeline_demo
    from superflow.pipeline.tools.inspect import describe_output
    from superflow.synth import SynthConfig, parse_image_size
    from superflow.pipeline.tools.validate import validate_output

    try:
        sizes: dict[str, int] = {}
        if keyframes is not None:
            sizes["keyframes"] = keyframes
        if azimuth_steps is not None:
            sizes["azimuth_steps"] = azimuth_steps
        if image_size is not None:
            sizes["image_width"], sizes["image_height"] = parse_image_size(image_size)
        synth = SynthConfig(out=DemoPaths.under(workdir).world, skip_existing=True, **sizes)
        world_text, result = run_pipeline_demo(workdir, synth=synth, workers=workers, superpixels=superpixels,
                                                 overrides=overrides)
        click.echo(world_text)
        click.echo(result.summary.format())
        report = validate_output(result.out)
        click.echo(report.format())
        click.echo(describe_output(result.out))
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    if not (result.summary.ok and report.ok):
        sys.exit(1)
