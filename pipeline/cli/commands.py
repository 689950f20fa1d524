"""The pipeline's commands, in the order `superflow-pipeline --help` lists them, built over a dataset
catalog (the production `ADAPTERS`, or a longer one: `superflow.cli` adds the synthetic world's)."""

from __future__ import annotations

from collections.abc import Sequence

import click

from superflow.pipeline.cli.run import run_command, scans_command
from superflow.pipeline.cli.tools import clean_work_command, inspect_command, validate_command
from superflow.pipeline.cli.vfm import export_vfm_command
from superflow.pipeline.datasets.catalog import AdapterEntry


def pipeline_commands(adapters: Sequence[AdapterEntry]) -> tuple[click.Command, ...]:
    """run, inspect, validate, scans, export-vfm, clean-work."""
    return (run_command(adapters), inspect_command(adapters), validate_command(adapters), scans_command(adapters),
            export_vfm_command, clean_work_command)
