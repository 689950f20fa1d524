"""The `scans` and `synth-kitti` commands of `superflow-pipeline` (thin: parse, call one library
function). Registered on the group in `superflow.pipeline.cli`."""

from __future__ import annotations

import logging
from pathlib import Path

import click

from superflow.pipeline.datasets.catalog import ADAPTER_NAMES
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)


@click.command("scans")
@click.option("--dataset", "dataset", required=True, type=click.Choice(ADAPTER_NAMES),
              help="Dataset adapter.")
@click.option("--dataroot", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Dataset root (SemanticKITTI: the folder holding sequences/ or dataset/sequences/).")
@click.option("--version", "version", default=None, help="nuScenes table folder [default: v1.0-trainval].")
@click.option("--split", default=None, type=click.Choice(["train", "valid", "test"]),
              help="SemanticKITTI official split [default: every sequence present].")
@click.option("--max-scans-per-shard", default=200, show_default=True, type=click.IntRange(min=1),
              help="Cap on scans per scans group (units.max_scans).")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder: frames.parquet, scans/scan-NNNNN.zarr, config.yaml.")
def scans_command(dataset: str, dataroot: Path, version: str | None, split: str | None,
                  max_scans_per_shard: int, out: Path) -> None:
    """Write labelled, camera-free scans for downstream training and evaluation.

    An alias of `superflow-pipeline run --dataset D --dataroot R --out O output.layout=scans`, which
    also takes --limit, --force, --strict, --scheduler and every other run option.
    """
    from superflow.pipeline.run.scans import write_scans

    try:
        result = write_scans(dataset, dataroot, out, version=version, split=split, max_scans_per_shard=max_scans_per_shard)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(result.summary.format())
    click.echo(f"wrote scans of {dataset} to {out}")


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
