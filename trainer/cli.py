"""`superflow-train`: thin click commands over the trainer library."""

from __future__ import annotations

import logging

import click


@click.group()
@click.option("--log-level", default="INFO", show_default=True, help="Python logging level.")
def main(log_level: str) -> None:
    """Pretrain and evaluate 3D backbones from SuperFlow shards."""
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
