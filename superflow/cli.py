"""`superflow-pipeline`: the pipeline's commands and the synthetic world's, on one group.

The command line is the one floor allowed to import both `superflow.pipeline` and `superflow.synth`
(docs/ARCHITECTURE.md): the pipeline's commands (`superflow.pipeline.cli`) are built over every dataset
this command line knows, the production adapters and the synthetic world's
(`superflow.synth.datasets.ALL_ADAPTERS`), and the world's own commands (`superflow.synth.cli`:
synth, synth-kitti, demo) sit beside them.
"""

from __future__ import annotations

import logging

import click

from superflow.pipeline.cli.commands import pipeline_commands
from superflow.synth.cli import SYNTH_COMMANDS
from superflow.synth.datasets import ALL_ADAPTERS


LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


@click.group()
@click.option("--log-level", default="INFO", show_default=True, type=click.Choice(LOG_LEVELS, case_sensitive=False),
              help="Python logging level.")
def pipeline_main(log_level: str) -> None:
    """Turn raw driving datasets into SuperFlow training shards."""
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")


for _command in (*pipeline_commands(ALL_ADAPTERS), *SYNTH_COMMANDS):
    pipeline_main.add_command(_command)
