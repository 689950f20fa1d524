"""`superflow-train`: thin click commands over the trainer library."""

from __future__ import annotations

import logging
from pathlib import Path

import click


@click.group()
@click.option("--log-level", default="INFO", show_default=True, help="Python logging level.")
def main(log_level: str) -> None:
    """Pretrain and evaluate 3D backbones from SuperFlow shards."""
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@main.command("pretrain")
@click.option("--data", "data_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Pipeline output folder (frames.parquet, shards/).")
@click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Run folder: config.yaml, metrics.csv, checkpoints/, backbone.pt.")
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="YAML file over the defaults (superflow.trainer.settings.PretrainConfig).")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its newest checkpoint.")
@click.argument("overrides", nargs=-1)
def pretrain_command(data_dir: Path, run_dir: Path, config_path: Path | None, resume: bool,
                     overrides: tuple[str, ...]) -> None:
    """Pretrain a 3D backbone on SuperFlow shards; OVERRIDES are key=value (e.g. optim.epochs=10).

    Distributed: torchrun --nproc_per_node=N -m superflow.trainer.cli pretrain ...
    """
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.pretrain.loop import pretrain
    from superflow.trainer.settings import PretrainConfig

    try:
        config = resolve_config(PretrainConfig, config_path, overrides)
        result = pretrain(config, data_dir, run_dir, resume=resume)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    if result.backbone is not None:
        terms = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
        click.echo(f"pretrained {result.steps} steps ({terms}); backbone: {result.backbone}")


if __name__ == "__main__":
    main()
