"""The commands that drive the synthetic world (thin: parse, call one library function): `synth` (the
nuScenes-format world), `synth-kitti` (its SemanticKITTI counterpart) and `demo` (the pipeline half
of `make demo`). `superflow.cli` puts them on the `superflow-pipeline` group beside the pipeline's."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from superflow.schemas.errors import SuperFlowError
from superflow.synth.config import SynthConfig

# The generator's own defaults, shown in the demo's --help (the demo leaves a size it is not given to them).
_SYNTH = SynthConfig(out=Path("."))


@click.command("synth")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Dataroot to write (tables go to OUT/<version>/).")
@click.option("--scenes", default=2, show_default=True, type=click.IntRange(min=1), help="Number of scenes.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Generator seed.")
@click.option("--image-size", default="640x360", show_default=True, help="Camera image size WIDTHxHEIGHT.")
@click.option("--keyframes", default=40, show_default=True, type=click.IntRange(min=1),
              help="Keyframes per scene, 0.5 s apart (40 = a 20 s scene).")
@click.option("--version", "version", default="v1.0-trainval", show_default=True, help="nuScenes version folder name.")
@click.option("--azimuth-steps", default=1152, show_default=True, type=click.IntRange(min=32),
              help="LiDAR firings per revolution (1152: 36.9k rays, ~34k returns per sweep as in nuScenes).")
@click.option("--skip-existing", is_flag=True, help="Keep data files already on disk; tables are rewritten.")
def synth_command(out: Path, scenes: int, seed: int, image_size: str, keyframes: int, version: str, azimuth_steps: int,
                  skip_existing: bool) -> None:
    """Write a synthetic world in the nuScenes v1.0 format (plus ground truth in OUT/superflow_gt/)."""
    from superflow.synth.config import SynthConfig, parse_image_size
    from superflow.synth.generate import generate_world

    try:
        width, height = parse_image_size(image_size)
        config = SynthConfig(out=out, scenes=scenes, seed=seed, image_width=width, image_height=height,
                             keyframes=keyframes, version=version, skip_existing=skip_existing,
                             azimuth_steps=azimuth_steps)
        summary = generate_world(config)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"wrote {len(summary.scenes)} scenes to {summary.dataroot} ({summary.version}) in {summary.seconds:.1f} s "
               f"({summary.cpu_seconds:.1f} s CPU)")


@click.command("synth-kitti")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder to write dataset/sequences/NN/ into.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Generator seed.")
@click.option("--sequences", default="00,08", show_default=True, help="Comma-separated two-digit sequences.")
@click.option("--scans", "scans_per_sequence", default=3, show_default=True, type=click.IntRange(min=1),
              help="Scans per sequence (10 Hz).")
@click.option("--azimuth-steps", default=360, show_default=True, type=click.IntRange(min=32),
              help="LiDAR firings per revolution.")
@click.option("--beams", default=64, show_default=True, type=click.Choice(["32", "64"]), help="LiDAR beams.")
def synth_kitti_command(out: Path, seed: int, sequences: str, scans_per_sequence: int, azimuth_steps: int,
                        beams: str) -> None:
    """Write a small synthetic dataset in the SemanticKITTI format (velodyne, labels, calib, poses, times)."""
    from superflow.synth.kitti import write_synthetic_kitti

    try:
        result = write_synthetic_kitti(
            out, sequences=tuple(s.strip() for s in sequences.split(",") if s.strip()),
            scans_per_sequence=scans_per_sequence, seed=seed, azimuth_steps=azimuth_steps, beams=int(beams),
        )
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"wrote sequences {', '.join(result.sequences)} to {result.root} in {result.seconds:.1f} s")


@click.command("demo")
@click.option("--workdir", default="data/demo", show_default=True, type=click.Path(file_okay=False, path_type=Path),
              help="Where the world and the shards go (reused by later runs).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=1), help="Local worker processes.")
@click.option("--superpixels", default=None,
              help="Superpixel backend, e.g. synthetic_gt or feature_clusters (label-free) [default: the pipeline's].")
@click.option("--keyframes", default=None, type=click.IntRange(min=1),
              help=f"Keyframes per scene [default: {_SYNTH.keyframes}, as synth].")
@click.option("--azimuth-steps", default=None, type=click.IntRange(min=32),
              help=f"LiDAR firings per revolution [default: {_SYNTH.azimuth_steps}, as synth; make demo passes 576].")
@click.option("--image-size", default=None,
              help=f"Camera image size WIDTHxHEIGHT [default: {_SYNTH.image_width}x{_SYNTH.image_height}, as synth].")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="A pipeline setting, e.g. --set superpixels.feature_clusters.k=24 (repeatable).")
def demo_command(workdir: Path, workers: int, superpixels: str | None, keyframes: int | None,
                 azimuth_steps: int | None, image_size: str | None, overrides: tuple[str, ...]) -> None:
    """Generate the default synthetic world, read it back, preprocess it and validate the shards."""
    from superflow.pipeline.tools.inspect import describe_output
    from superflow.pipeline.tools.validate import validate_output
    from superflow.synth.config import SynthConfig, parse_image_size
    from superflow.synth.datasets import ALL_ADAPTERS
    from superflow.synth.demo import DemoPaths, run_pipeline_demo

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
        report = validate_output(result.out, adapters=ALL_ADAPTERS)
        click.echo(report.format())
        click.echo(describe_output(result.out, adapters=ALL_ADAPTERS))
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    if not (result.summary.ok and report.ok):
        sys.exit(1)


SYNTH_COMMANDS: tuple[click.Command, ...] = (synth_command, demo_command, synth_kitti_command)
