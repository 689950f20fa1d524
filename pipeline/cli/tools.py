"""The `inspect` and `validate` commands of `superflow-pipeline` (thin: parse, call one library
function), over the datasets of the catalog they are built with (`commands.py`): a shard folder's
config.yaml names its dataset, which both may read."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import click

from superflow.pipeline.datasets.catalog import AdapterEntry
from superflow.schemas.errors import SuperFlowError


def inspect_command(adapters: Sequence[AdapterEntry]) -> click.Command:
    """`superflow-pipeline inspect`."""

    @click.command("inspect")
    @click.argument("out", type=click.Path(exists=True, file_okay=False, path_type=Path))
    @click.option("--sample", help="Sample token to show [default: the first ok one].")
    @click.option("--png", "png_dir", type=click.Path(file_okay=False, path_type=Path),
                  help="Also write a PNG of the sample (superpixels over the six images, points by superpoint).")
    def inspect(out: Path, sample: str | None, png_dir: Path | None) -> None:
        """Summarise a shard folder and show one sample."""
        from superflow.pipeline.tools.inspect import describe_output

        try:
            click.echo(describe_output(out, sample=sample, png_dir=png_dir, adapters=adapters))
        except SuperFlowError as error:
            raise click.ClickException(str(error)) from error

    return inspect


def validate_command(adapters: Sequence[AdapterEntry]) -> click.Command:
    """`superflow-pipeline validate`."""

    @click.command("validate")
    @click.argument("out", type=click.Path(exists=True, file_okay=False, path_type=Path))
    def validate(out: Path) -> None:
        """Check every artifact of a shard folder against its schema and against each other."""
        from superflow.pipeline.tools.validate import validate_output

        try:
            report = validate_output(out, adapters=adapters)
        except SuperFlowError as error:
            raise click.ClickException(str(error)) from error
        click.echo(report.format())
        if not report.ok:
            sys.exit(1)

    return validate


@click.command("clean-work")
@click.option("--out", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="The output folder a run wrote (its work folder is OUT/work).")
def clean_work_command(out: Path) -> None:
    """Delete the stage outputs in OUT/work that no later stage needs any more (each unit's
    intermediates once its shard is written and verified; what runs do by default). A plain re-run
    still finds everything up to date."""
    from superflow.pipeline.run.clean_work import clean_work

    try:
        result = clean_work(out)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"released {result.released} intermediate output(s) in {out / 'work'}: "
               f"{result.bytes_before / 2**20:.1f} MiB -> {result.bytes_after / 2**20:.1f} MiB")
