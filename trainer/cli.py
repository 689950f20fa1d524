"""`superflow-train`: thin click commands over the trainer library.

Every command that writes a run folder (pretrain, linear-probe, finetune, semi, evaluate, report, demo)
holds `FOLDER/.lock` while it does: the pipeline's lock (`superflow.schemas.lock`: one writer at a time,
a killed run's lock taken over by the next), so two runs on one --out refuse the second naming the first.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import click

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")


@click.group()
@click.option("--log-level", default="INFO", show_default=True, type=click.Choice(LOG_LEVELS, case_sensitive=False),
              help="Python logging level.")
def main(log_level: str) -> None:
    """Pretrain and evaluate 3D backbones from SuperFlow shards."""
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")


@contextmanager
def run_folder_lock(folder: Path) -> Iterator[None]:
    """Hold `folder/.lock` for the block (OutputLockedError naming the owner if another run holds it).

    Under torchrun every rank runs the command on the same folder: rank 0 takes the lock for the job.
    """
    from superflow.schemas.lock import output_lock

    if int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    with output_lock(folder):
        yield


@main.command("pretrain")
@click.option("--data", "data_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Pipeline output folder (frames.parquet, shards/).")
@click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Run folder: config.yaml, metrics.csv, checkpoints/, backbone.pt.")
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="YAML file over the defaults (every key: docs/CONFIG.md, `superflow-train pretrain`).")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its newest checkpoint.")
@click.argument("overrides", nargs=-1)
def pretrain_command(data_dir: Path, run_dir: Path, config_path: Path | None, resume: bool,
                     overrides: tuple[str, ...]) -> None:
    """Pretrain a 3D backbone on SuperFlow shards; OVERRIDES are key=value (e.g. optim.epochs=10),
    every key in docs/CONFIG.md.

    Distributed: torchrun --nproc_per_node=N -m superflow.trainer.cli pretrain ...
    """
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.pretrain.loop import pretrain
    from superflow.trainer.settings import PretrainConfig

    try:
        config = resolve_config(PretrainConfig, config_path, overrides)
        with run_folder_lock(run_dir):
            result = pretrain(config, data_dir, run_dir, resume=resume)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    if result.backbone is not None:
        terms = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
        click.echo(f"pretrained {result.steps} steps ({terms}); backbone: {result.backbone}")


_DATA_HELP = "A pipeline shard folder or a `superflow-pipeline scans` folder (frames.parquet + groups)."


def _train_options(command: click.Command) -> click.Command:
    """The options linear-probe and finetune share."""
    options = [
        click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
                     help=_DATA_HELP),
        click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
                     help="Run folder: config.yaml, metrics.csv, model.pt."),
        click.option("--init", "init", required=True,
                     help="A pretraining export (RUN/backbone.pt or the pretraining run folder), or `random`."),
        click.option("--fraction", default=None, type=float,
                     help="Label fraction of the training scans (0.01 = 1%); sets data.fraction [default 1.0]."),
        click.option("--split-file", default=None, type=click.Path(dir_okay=False, path_type=Path),
                     help="Label-splits JSON, written once and reused [default: DATA/label_splits.json]."),
        click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="YAML file over the defaults (every key: docs/CONFIG.md, `linear-probe / finetune`)."),
        click.argument("overrides", nargs=-1),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _run_training(mode: str, data_dir: Path, run_dir: Path, init: str, fraction: float | None, split_file: Path | None,
                  config_path: Path | None, overrides: tuple[str, ...]) -> None:
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.config import DownstreamConfig
    from superflow.trainer.downstream.train import train_downstream

    extra = (f"data.fraction={fraction}",) if fraction is not None else ()
    try:
        config = resolve_config(DownstreamConfig, config_path, (*overrides, *extra))
        with run_folder_lock(run_dir):
            result = train_downstream(config, data_dir, run_dir, mode=mode, init=init, split_file=split_file)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
    click.echo(f"{mode}: {result.steps} steps on {len(result.selection.train)} scans ({losses}); model: {result.model_path}")


@main.command("linear-probe")
@_train_options
def linear_probe_command(data_dir: Path, run_dir: Path, init: str, fraction: float | None, split_file: Path | None,
                         config_path: Path | None, overrides: tuple[str, ...]) -> None:
    """Train a linear head on a frozen backbone (eval mode, BatchNorm included); OVERRIDES are key=value
    (every key: docs/CONFIG.md)."""
    _run_training("linear_probe", data_dir, run_dir, init, fraction, split_file, config_path, overrides)


@main.command("finetune")
@_train_options
def finetune_command(data_dir: Path, run_dir: Path, init: str, fraction: float | None, split_file: Path | None,
                     config_path: Path | None, overrides: tuple[str, ...]) -> None:
    """Fine-tune backbone (lr 0.001) and head (lr 0.01) with CE + Lovasz; OVERRIDES are key=value
    (every key: docs/CONFIG.md)."""
    _run_training("finetune", data_dir, run_dir, init, fraction, split_file, config_path, overrides)


def _floats(text: str | None) -> tuple[float, ...]:
    if not text:
        return ()
    try:
        return tuple(float(item) for item in text.split(",") if item.strip())
    except ValueError:
        raise click.BadParameter(f"expected comma-separated metres such as 0.1,0.3,1.0; got {text!r}") from None


@main.command("evaluate")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help=_DATA_HELP)
@click.option("--model", "model_path", required=True, type=click.Path(exists=True, path_type=Path),
              help="RUN/model.pt (or the run folder) of linear-probe / finetune.")
@click.option("--sigma", default=None, type=float, help="Temporal-voting distance threshold in metres [default 0.3].")
@click.option("--no-voting", is_flag=True, help="Score without temporal voting only.")
@click.option("--sweep", default=None, help="Also score voting at these sigmas, e.g. 0.1,0.2,0.3,0.5,1.0.")
@click.option("--val-scenes", default=None, help="Comma-separated validation scenes [default: those of model.pt].")
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N.")
@click.option("--corruptions", default=None,
              help="Also score nuScenes-C corruptions -> RUN/robustness.json: `all`, or e.g. fog,snow:heavy,beam_missing:1.")
@click.option("--reference", default=None, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Run folder of the CE reference model (e.g. the random-init run); without it: RR and mRR only.")
@click.option("--seed", default=None, type=int, help="Base seed of the corruptions [default 1205, Robo3D's].")
def evaluate_command(data_dir: Path, model_path: Path, sigma: float | None, no_voting: bool, sweep: str | None,
                     val_scenes: str | None, device: str, corruptions: str | None, reference: Path | None,
                     seed: int | None) -> None:
    """Per-class IoU and mIoU on every validation point, with and without temporal voting -> RUN/eval.json.

    With --corruptions, also mIoU per corruption and severity, CE (against --reference), RR, mCE, mRR.
    """
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.evaluate import DEFAULT_SIGMA, evaluate_model, format_result

    scenes = [s.strip() for s in val_scenes.split(",") if s.strip()] if val_scenes else None
    if (reference is not None or seed is not None) and corruptions is None:
        raise click.UsageError("--reference and --seed apply to --corruptions; pass --corruptions all (or a list)")
    run_dir = model_path if model_path.is_dir() else model_path.parent  # where eval.json goes
    try:
        with run_folder_lock(run_dir):
            result = evaluate_model(model_path, data_dir, sigma=DEFAULT_SIGMA if sigma is None else sigma,
                                    voting=not no_voting, sweep=_floats(sweep), val_scenes=scenes, device=device)
            click.echo(format_result(result))
            if corruptions is not None:
                from superflow.trainer.robustness.evaluate import evaluate_robustness, format_robustness
                from superflow.trainer.robustness.table import DEFAULT_SEED, parse_spec

                robust = evaluate_robustness(model_path, data_dir, parse_spec(corruptions), reference=reference,
                                             seed=DEFAULT_SEED if seed is None else seed, sigma=result.sigma,
                                             voting=not no_voting, val_scenes=scenes, device=device, clean=result)
                click.echo(format_robustness(robust))
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error


@main.command("report")
@click.option("--runs", "first_run", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Evaluated run folders (RUN/eval.json): --runs RUN1 RUN2 ...")
@click.argument("more_runs", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for results.md and the PNGs.")
def report_command(first_run: Path, more_runs: tuple[Path, ...], out_dir: Path) -> None:
    """The Table-2-shaped markdown table, per-class IoU bars and a BEV figure of evaluated runs; runs with
    robustness.json (evaluate --corruptions) also fill a Robo3D-shaped table (mCE, mRR, eight corruptions)."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.report import build_report

    try:
        with run_folder_lock(out_dir):
            report = build_report([first_run, *more_runs], out_dir)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(report.text)
    click.echo(f"wrote {', '.join(str(p) for p in report.files)}")



@main.command("demo")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Shards of `superflow-pipeline demo` (semantic superpixels: --superpixels synthetic_gt).")
@click.option("--workdir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for the pretraining run, both linear probes and the report.")
@click.option("--fresh", is_flag=True, help="Replace the runs an earlier demo left in --workdir.")
@click.option("--pretrain-epochs", default=5, show_default=True, type=click.IntRange(min=1))
@click.option("--probe-epochs", default=100, show_default=True, type=click.IntRange(min=1))
@click.option("--no-progress", is_flag=True, help="No progress bars.")
def demo_command(data_dir: Path, workdir: Path, fresh: bool, pretrain_epochs: int, probe_epochs: int,
                 no_progress: bool) -> None:
    """Trainer half of `make demo`: pretrain, linear-probe pretrained and random backbones, evaluate, report."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.demo import DemoSettings, format_demo, run_trainer_demo

    settings = DemoSettings(pretrain_epochs=pretrain_epochs, probe_epochs=probe_epochs, progress=not no_progress)
    try:
        with run_folder_lock(workdir):
            result = run_trainer_demo(data_dir, workdir, settings, fresh=fresh)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(format_demo(result))


@main.command("semi")
@_train_options
@click.option("--resume", is_flag=True, help="Continue the run in --out from its newest checkpoint.")
def semi_command(data_dir: Path, run_dir: Path, init: str, fraction: float | None, split_file: Path | None,
                 config_path: Path | None, overrides: tuple[str, ...], resume: bool) -> None:
    """LaserMix semi-supervised fine-tuning with a mean teacher (model.pt = the teacher); OVERRIDES are key=value."""
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.config import SemiConfig
    from superflow.trainer.semi.train import train_semi

    extra = (f"data.fraction={fraction}",) if fraction is not None else ()
    try:
        config = resolve_config(SemiConfig, config_path, (*overrides, *extra))
        with run_folder_lock(run_dir):
            result = train_semi(config, data_dir, run_dir, init=init, split_file=split_file, resume=resume)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
    click.echo(f"semi: {result.steps} steps, {len(result.selection.train)} labelled scans ({losses}); "
               f"model (teacher): {result.model_path}")


@main.command("similarity")
@click.option("--model", "backbone", required=True, type=click.Path(exists=True, path_type=Path),
              help="An exported backbone: RUN/backbone.pt (or the pretraining run folder).")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A pipeline shard folder (pairs, superpixels, teacher features).")
@click.option("--sample", "token", required=True, help="Sample token (frames.parquet sample_token).")
@click.option("--point", default=None, type=click.IntRange(min=0),
              help="Query point (row of the sample's points) [default: near the front-most camera's centre].")
@click.option("--image", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="The query camera's image of this sample, drawn under the points [default: black canvas].")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False, path_type=Path), help="PNG to write.")
def similarity_command(backbone: Path, data_dir: Path, token: str, point: int | None, image: Path | None,
                       out_path: Path) -> None:
    """Cosine similarity of 3D backbone features to a query point, beside the 2D teacher's (per superpixel)."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.similarity import similarity_figure

    try:
        maps, path = similarity_figure(backbone, data_dir, token, out_path, point=point, image=image)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(f"similarity of point {maps.query} (camera {maps.camera}, {len(maps.point_index)} points): {path}")


if __name__ == "__main__":
    main()
