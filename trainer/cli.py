"""`superflow-train`: thin click commands over the trainer library.

Every command that writes a run folder (pretrain, linear-probe, finetune, semi, evaluate, report, demo)
holds `FOLDER/.lock` while it does: the pipeline's lock (`superflow.schemas.lock`: one writer at a time,
a killed run's lock taken over by the next), so two runs on one --out refuse the second naming the first.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
import contextlib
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
    A folder the lock had to create is removed again if the command left it empty.
    """
    from superflow.schemas.lock import output_lock

    if int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    created = not folder.exists()
    try:
        with output_lock(folder):
            yield
    finally:
        if created:  # a command refused before writing anything leaves no folder behind (only an empty one goes)
            with contextlib.suppress(OSError):
                folder.rmdir()


@main.command("pretrain")
@click.option("--data", "data_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Training shard folder of `superflow-pipeline run` (frames.parquet, shards/; not a scans folder).")
@click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Run folder: config.yaml, metrics.csv, checkpoints/, backbone.pt.")
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="YAML file over the defaults (every key: docs/CONFIG.md, `superflow-train pretrain / ablate`).")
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


def _train_options(section: str) -> Callable[[click.Command], click.Command]:
    """The options linear-probe, finetune and semi share; ``section`` is the command's docs/CONFIG.md heading."""
    return lambda command: _add_train_options(command, section)


def _add_train_options(command: click.Command, section: str) -> click.Command:
    options = [
        click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
                     help=_DATA_HELP),
        click.option("--out", "run_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
                     help="Run folder: config.yaml, metrics.csv, model.pt."),
        click.option("--init", "init", required=True,
                     help="A pretraining export (RUN/backbone.pt or the pretraining run folder), or `random`."),
        click.option("--fraction", "--portion", "fraction", default=None,
                     help="Data portion of the training scans: 1%, 10%, half, full, or a fraction (0.01 = 1%); "
                          "sets data.fraction [default full]. Chosen by data.portion_rule (docs/DATASETS.md)."),
        click.option("--portion-file", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help="A list of the training scans (one token a line; e.g. a published list, or RUN/portion.txt) "
                          "instead of the rule's; its '# portion:' header or --fraction names its portion."),
        click.option("--split-file", default=None, type=click.Path(dir_okay=False, path_type=Path),
                     help="Label-splits JSON of the scene_nested rule, written once and reused; the stride rule's "
                          "lists go to portions/ beside it [default: DATA/label_splits.json, DATA/portions/]."),
        click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                     help=f"YAML file over the defaults (every key: docs/CONFIG.md, `{section}`)."),
        click.argument("overrides", nargs=-1),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _fraction_overrides(fraction: str | None, portion_file: Path | None) -> tuple[str, ...]:
    """``data.fraction=...`` from --fraction (a portion name or a number), else from --portion-file's header."""
    from superflow.trainer.downstream.selection import header_portion
    from superflow.trainer.eval.portions import parse_portion, read_portion_file

    if fraction is not None:
        return (f"data.fraction={parse_portion(fraction)!r}",)
    if portion_file is None:
        return ()
    named = header_portion(portion_file, read_portion_file(portion_file).header)
    if named is None:
        raise click.UsageError(f"{portion_file} names no portion (no '# portion:' line): say which it is, "
                               "e.g. --fraction 1%")
    return (f"data.fraction={named!r}",)


def _run_training(mode: str, data_dir: Path, run_dir: Path, init: str, fraction: str | None, portion_file: Path | None,
                  split_file: Path | None, config_path: Path | None, overrides: tuple[str, ...]) -> None:
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.config import DownstreamConfig
    from superflow.trainer.downstream.train import train_downstream

    try:
        extra = _fraction_overrides(fraction, portion_file)
        config = resolve_config(DownstreamConfig, config_path, (*overrides, *extra))
        with run_folder_lock(run_dir):
            result = train_downstream(config, data_dir, run_dir, mode=mode, init=init, split_file=split_file,
                                      portion_file=portion_file)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    losses = ", ".join(f"{k} {v:.4f}" for k, v in result.losses.items())
    click.echo(f"{mode}: {result.steps} steps on {len(result.selection.train)} scans ({losses}); model: {result.model_path}")


@main.command("linear-probe")
@_train_options("superflow-train linear-probe / finetune")
def linear_probe_command(data_dir: Path, run_dir: Path, init: str, fraction: str | None, portion_file: Path | None,
                         split_file: Path | None, config_path: Path | None, overrides: tuple[str, ...]) -> None:
    """Train a linear head on a frozen backbone (eval mode, BatchNorm included); OVERRIDES are key=value
    (every key: docs/CONFIG.md)."""
    _run_training("linear_probe", data_dir, run_dir, init, fraction, portion_file, split_file, config_path, overrides)


@main.command("finetune")
@_train_options("superflow-train linear-probe / finetune")
def finetune_command(data_dir: Path, run_dir: Path, init: str, fraction: str | None, portion_file: Path | None,
                     split_file: Path | None, config_path: Path | None, overrides: tuple[str, ...]) -> None:
    """Fine-tune backbone (lr 0.001) and head (lr 0.01) with CE + Lovasz; OVERRIDES are key=value
    (every key: docs/CONFIG.md)."""
    _run_training("finetune", data_dir, run_dir, init, fraction, portion_file, split_file, config_path, overrides)


@main.command("portions")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help=_DATA_HELP)
@click.option("--val-scenes", default=None, help="Comma-separated validation scenes [default: the last scene by name].")
@click.option("--rule", default="auto", show_default=True, type=click.Choice(["auto", "stride", "scene_nested"]),
              help="data.portion_rule: auto = scene_nested for nuScenes, stride for every other dataset.")
@click.option("--split-file", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="As finetune's [default: DATA/label_splits.json; the stride lists in DATA/portions/].")
def portions_command(data_dir: Path, val_scenes: str | None, rule: str, split_file: Path | None) -> None:
    """Write the data portions' list files (1%, 10%, half, full) and print their sizes, before any training."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.scans import load_scan_index
    from superflow.trainer.downstream.selection import SPLIT_FILE_NAME, rule_portions
    from superflow.trainer.eval.portions import portion_label

    scenes = [s.strip() for s in val_scenes.split(",") if s.strip()] if val_scenes else []
    if split_file is None and not os.access(data_dir, os.W_OK):
        raise click.UsageError(f"{data_dir} is read-only: pass --split-file DIR/{SPLIT_FILE_NAME} (the stride lists then go to DIR/portions/)")
    try:
        index = load_scan_index(data_dir)
        chosen = rule_portions(index, val_scenes=scenes, rule=rule, split_file=split_file or data_dir / SPLIT_FILE_NAME)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    first = chosen[0]
    click.echo(f"{index.dataset}: {len(first.universe)} training scans, validation {', '.join(first.val_scenes)} "
               f"({len(first.val)} scans); rule {first.rule}")
    for selection in chosen:
        click.echo(f"  {portion_label(selection.fraction):>5} {len(selection.train):>7} scans  {selection.split_file}")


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
              help="Also score Robo3D's corruptions at nuScenes-C's severities -> RUN/robustness.json: `all`, "
                   "or e.g. fog,snow:heavy,beam_missing:1.")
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


def _meta(items: tuple[str, ...]) -> dict[str, bool]:
    meta = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or value.strip().lower() not in ("true", "false"):
            raise click.BadParameter(f"expected KEY=true|false such as use_external=true; got {item!r}", param_hint="--meta")
        meta[key.strip()] = value.strip().lower() == "true"
    return meta


@main.command("predict")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help=_DATA_HELP)
@click.option("--model", "model_path", required=True, type=click.Path(exists=True, path_type=Path),
              help="RUN/model.pt (or the run folder) of linear-probe / finetune / semi.")
@click.option("--format", "format_name", required=True, type=click.Choice(["nuscenes-lidarseg", "semantickitti"]),
              help="The benchmark's layout: nuScenes-lidarseg results folder or SemanticKITTI sequences/NN/predictions/.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="The results folder to write (new or empty).")
@click.option("--voting", is_flag=True, help="Predict with temporal voting (the t-1 / t+1 scans vote, as in evaluate).")
@click.option("--sigma", default=None, type=float, help="Temporal-voting distance threshold in metres [default 0.3].")
@click.option("--scenes", default=None, help="Comma-separated scenes (sequences) to predict [default: every scene].")
@click.option("--dataroot", default=None, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="The dataset root the scans came from: nuScenes needs its tables for the file names; both "
                   "check every stored scan against its point file [default: none; required for nuScenes].")
@click.option("--split", default=None, help="nuScenes only: the split these scans are, lidarseg/<split>/ (e.g. val, test).")
@click.option("--meta", multiple=True,
              help="nuScenes only, repeatable: a submission.json meta value, e.g. use_external=true "
                   "[default: use_lidar=true, the other four false].")
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def predict_command(data_dir: Path, model_path: Path, format_name: str, out_dir: Path, voting: bool,
                    sigma: float | None, scenes: str | None, dataroot: Path | None, split: str | None,
                    meta: tuple[str, ...], device: str, no_progress: bool) -> None:
    """A trained model's class for every point of every scan, written in a benchmark's own format for its
    official scorer (nuscenes-devkit lidarseg, semantic-kitti-api)."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.evaluate import DEFAULT_SIGMA
    from superflow.trainer.predict.run import PredictOptions, format_predict, predict_folder

    if sigma is not None and not voting:
        raise click.UsageError("--sigma sets temporal voting's threshold; pass --voting too")
    chosen = tuple(s.strip() for s in scenes.split(",") if s.strip()) if scenes else ()
    options = PredictOptions(sigma=(DEFAULT_SIGMA if sigma is None else sigma) if voting else None, scenes=chosen,
                             dataroot=dataroot, split=split, meta=_meta(meta), device=device, progress=not no_progress)
    try:
        result = predict_folder(model_path, data_dir, format_name, out_dir, options)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(format_predict(result))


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
@click.option("--pretrain-epochs", default=5, show_default=True, type=click.IntRange(min=1),
              help="Pretraining epochs over the demo shards (optim.epochs of the pretraining run).")
@click.option("--probe-epochs", default=100, show_default=True, type=click.IntRange(min=1),
              help="Epochs of each linear probe, pretrained and random-init (optim.epochs of the probes).")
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


@main.command("ablate")
@click.option("--grid", "grid", required=True,
              help="components, sweeps, timespan, teacher, or a FILE.yaml of rows (docs/ABLATE.md).")
@click.option("--data", "data_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Shards every row pretrains on (unless --row-data) and every probe trains and evaluates on.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Ablation folder: one run folder per cell, ablation.md/.json/.png.")
@click.option("--seeds", default=3, show_default=True, type=click.IntRange(min=1), help="Seeds 0..N-1 per row.")
@click.option("--probe", default="lp", show_default=True, type=click.Choice(["lp", "finetune", "both"]),
              help="Linear probing, a few-shot fine-tune, or both, per cell.")
@click.option("--fraction", default=0.01, show_default=True, type=float, help="Label fraction of the fine-tune.")
@click.option("--preset", "preset_name", default="paper", show_default=True, type=click.Choice(["paper", "demo"]),
              help="Base sizes: the trainer's defaults (paper) or superflow-train demo's (a CPU-sized network).")
@click.option("--config", "config_path", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Pretraining YAML over the defaults (e.g. a run's config.yaml; every key: docs/CONFIG.md, "
                   "`superflow-train pretrain / ablate`).")
@click.option("--probe-config", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Downstream YAML over the defaults, for both probes.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="Pretraining override for every row, e.g. --set optim.epochs=2 (repeatable; rows override it; "
                   "every key: docs/CONFIG.md) [default: none].")
@click.option("--probe-set", "probe_sets", multiple=True, metavar="KEY=VALUE",
              help="Downstream override for both probes of every row (repeatable) [default: none].")
@click.option("--row-data", multiple=True, metavar="ROW=DIR",
              help="This row pretrains on DIR, e.g. --row-data baseline=SHARDS_WITHOUT_VC (repeatable) [default: --data].")
@click.option("--cell", "cell", default=None, metavar="I/N", help="Run only every N-th unit from I (0 <= I < N).")
@click.option("--only", multiple=True, metavar="ROW", help="Run only this row's cells (repeatable) [default: every row].")
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(min=1),
              help="Units run side by side on this machine (worker processes).")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(min=1), help="Torch threads per job.")
@click.option("--device", default="auto", show_default=True, help="run.device of every run: auto, cpu, cuda, cuda:N.")
@click.option("--report-only", is_flag=True, help="Run nothing: collect the finished cells into the table.")
def ablate_command(grid: str, data_dir: Path, out_dir: Path, seeds: int, probe: str, fraction: float,
                   preset_name: str, config_path: Path | None, probe_config: Path | None, sets: tuple[str, ...],
                   probe_sets: tuple[str, ...], row_data: tuple[str, ...], cell: str | None, only: tuple[str, ...],
                   jobs: int, threads: int, device: str, report_only: bool) -> None:
    """Run an ablation grid over seeds (each row x seed x probe its own resumable run folder) and print
    the table: mean +- std, the difference to the first and previous rows, and whether it exceeds the
    seed spread."""
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.ablate.ablation import run_ablation
    from superflow.trainer.ablate.plan import parse_cell
    from superflow.trainer.ablate.options import settings_from_options

    try:
        settings = settings_from_options(
            grid=grid, data=data_dir, out=out_dir, seeds=seeds, probe=probe, fraction=fraction,
            preset_name=preset_name, config=config_path, probe_config=probe_config, sets=sets, probe_sets=probe_sets,
            row_data=row_data, device=device, threads=threads)
        report = run_ablation(settings, cell=parse_cell(cell) if cell else None, only=only, jobs=jobs,
                              report_only=report_only)
    except SuperFlowError as error:
        raise click.ClickException(str(error)) from error
    click.echo(report.text)
    click.echo(f"wrote {report.markdown}, {report.document}" + (f", {report.plot}" if report.plot else ""))
    if report.summary.failures:
        raise click.ClickException("cells failed: " + "; ".join(f"{k}: {v}" for k, v in report.summary.failures.items()))


@main.command("semi")
@_train_options("superflow-train semi")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its newest checkpoint.")
def semi_command(data_dir: Path, run_dir: Path, init: str, fraction: str | None, portion_file: Path | None,
                 split_file: Path | None, config_path: Path | None, overrides: tuple[str, ...], resume: bool) -> None:
    """LaserMix semi-supervised fine-tuning with a mean teacher (model.pt = the teacher); OVERRIDES are key=value
    (every key: docs/CONFIG.md)."""
    from superflow.schemas.config import resolve_config
    from superflow.schemas.errors import SuperFlowError
    from superflow.trainer.downstream.config import SemiConfig
    from superflow.trainer.semi.train import train_semi

    try:
        extra = _fraction_overrides(fraction, portion_file)
        config = resolve_config(SemiConfig, config_path, (*overrides, *extra))
        with run_folder_lock(run_dir):
            result = train_semi(config, data_dir, run_dir, init=init, split_file=split_file, portion_file=portion_file,
                                resume=resume)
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
