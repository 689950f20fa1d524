"""`superflow-pipeline`: thin click commands over the pipeline library."""

from __future__ import annotations

import logging
from pathlib import Path

import click


@click.group()
@click.option("--log-level", default="INFO", show_default=True, help="Python logging level.")
def main(log_level: str) -> None:
    """Turn raw driving datasets into SuperFlow training shards."""
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@main.command("synth")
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
def synth(out: Path, scenes: int, seed: int, image_size: str, keyframes: int, version: str, azimuth_steps: int,
          skip_existing: bool) -> None:
    """Write a synthetic world in the nuScenes v1.0 format (plus ground truth in OUT/superflow_gt/)."""
    from superflow.synth import SynthConfig, generate_world, parse_image_size
    from superflow.schemas.errors import SuperFlowError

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


def _register() -> None:
    # Explicit list of the commands that live in their own module.
    from superflow.pipeline.commands import demo_command, inspect_command, run, validate_command
    from superflow.pipeline.commands_scans import scans_command, synth_kitti_command
    from superflow.pipeline.commands_vfm import export_vfm_command

    for command in (run, inspect_command, validate_command, demo_command, scans_command, synth_kitti_command,
                    export_vfm_command):
        main.add_command(command)


_register()
