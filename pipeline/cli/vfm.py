"""`superflow-pipeline export-vfm`: a thin command over `superflow.pipeline.vfm.export` (listed by `commands.py`)."""

from __future__ import annotations

import logging
from pathlib import Path

import click


def _parse_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected HEIGHTxWIDTH such as 448x800, got {text!r}") from None
    return height, width


@click.command("export-vfm")
@click.option("--arch", required=True, type=click.Choice(["segformer", "clipseg"]), help="Model family.")
@click.option("--weights", default=None,
              help="A folder save_pretrained wrote (config.json + weights), or a Hugging Face hub id "
                   "[default: none; give it or --random-init].")
@click.option("--random-init", is_flag=True, help="Random weights (labelled random-init in the sidecar).")
@click.option("--tiny", is_flag=True, help="With --random-init: a tiny configuration (hidden sizes 16-32), for tests.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0), help="Seed of --random-init.")
@click.option("--input-size", default=None,
              help="HEIGHTxWIDTH to export at [default: segformer 448x800, clipseg 352x352 (square only)].")
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="The .onnx file to write; the sidecar goes to OUT.json.")
def export_vfm_command(arch: str, weights: str | None, random_init: bool, tiny: bool, seed: int,
                       input_size: str | None, out: Path) -> None:
    """Export a segmentation model to the superpixel ONNX contract plus its sidecar JSON."""
    from superflow.pipeline.vfm.export import ExportRequest, export_vfm
    from superflow.schemas.errors import SuperFlowError

    for name in ("onnx_ir", "onnxscript"):  # their INFO lines would drown ours
        logging.getLogger(name).setLevel(logging.WARNING)
    request = ExportRequest(arch=arch, out=out, weights=weights, random_init=random_init, seed=seed, tiny=tiny,
                            input_size=_parse_size(input_size))
    try:
        result = export_vfm(request)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    side = result.sidecar
    classes = len(set(side.classes) - {"ignore"})
    label = f"RANDOM-INIT (seed {seed})" if side.random_init else f"weights sha256 {side.source['weights_sha256'][:12]}"
    click.echo(f"wrote {result.model_path} and {result.sidecar_path}: {arch} {side.source['model_id']}, {label}, "
               f"{len(side.vocabulary)} channels -> {classes} nuScenes classes + ignore, input "
               f"{side.input_size[0]}x{side.input_size[1]}, torch vs onnxruntime max |diff| {side.max_abs_diff:.2e}, "
               f"{result.seconds:.1f} s")
