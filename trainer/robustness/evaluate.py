"""`evaluate_robustness`: mIoU of a trained model on corrupted validation scans, CE, RR, mCE, mRR.

For every (corruption, severity) asked for, the validation scans are read through a `CorruptedReader`
and scored exactly as `evaluate_model` scores clean ones: every point, without and with temporal
voting (the t-1 / t+1 scans are corrupted the same way, each with its own derived seed). Then, per
corruption over the severities evaluated (`metrics`): RR against the model's own clean mIoU, CE against
a reference model (``reference``: a run folder of ours, e.g. the random-init linear probe; it is
evaluated on the same corrupted scans when its ``robustness.json`` does not already hold them), and
their means mCE and mRR, each without and with voting.

Output: ``<run>/robustness.json`` (`write_robustness_json`), read back by `read_robustness_json` and
by ``superflow-train report``.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from superflow.trainer.documents import ROBUSTNESS
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.evaluate import (DEFAULT_SIGMA, EvalResult, Predictions, evaluate_command, score_scans,
                                                  voting_unavailable)
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import ScanReader, ScanRef, load_scan_index
from superflow.trainer.downstream.selection import time_ordered, validation_scenes
from superflow.trainer.errors import TrainerError
from superflow.trainer.pretrain.distributed import resolve_device
from superflow.trainer.robustness.base import CORRUPTIONS_VERSION, CorruptionError
from superflow.trainer.robustness.dataset import intensity_scale, num_beams
from superflow.trainer.robustness.metrics import RobustnessScores, summarize
from superflow.trainer.robustness.reader import CorruptedReader
from superflow.trainer.robustness.table import DEFAULT_SEED, SEVERITIES, corruption

logger = logging.getLogger(__name__)

VOTING = ("without_voting", "with_voting")


@dataclass
class RobustnessResult:
    """Scores of one robustness evaluation (mIoU fractions in [0, 1]).

    Attributes:
        clean: mIoU without / with voting on the clean scans.
        results: (corruption, severity) -> (mIoU without voting, with voting or None).
        scores: "without_voting" / "with_voting" -> CE, RR, mCE, mRR.
        reference: the reference run folder (None: no CE).
        derived_rings: ring ids came from elevation bins (the data stores none).
        seconds: wall time per (corruption, severity).
        path: the robustness.json written.
    """

    clean: tuple[float, float | None]
    results: dict[tuple[str, str], tuple[float, float | None]]
    scores: dict[str, RobustnessScores]
    reference: Path | None = None
    derived_rings: bool = False
    seconds: dict[tuple[str, str], float] = field(default_factory=dict)
    path: Path | None = None


def _run_dir(model_path: str | os.PathLike[str]) -> Path:
    path = Path(model_path)
    return path if path.is_dir() else path.parent


def evaluate_robustness(
    model_path: str | os.PathLike[str],
    data_dir: str | os.PathLike[str],
    entries: Sequence[tuple[str, str]],
    *,
    reference: str | os.PathLike[str] | None = None,
    seed: int = DEFAULT_SEED,
    sigma: float = DEFAULT_SIGMA,
    voting: bool = True,
    val_scenes: Sequence[str] | None = None,
    device: str = "auto",
    clean: EvalResult | None = None,
    write: bool = True,
) -> RobustnessResult:
    """Score ``model_path`` on each (corruption, severity) of ``entries`` (see the module docstring).

    Args:
        model_path: ``<run>/model.pt`` or the run folder.
        data_dir: a shard or scans folder with the model's classes.
        entries: (corruption, severity) pairs, e.g. from `table.parse_spec`.
        reference: run folder of the CE reference model (None: RR only).
        seed: the base seed; each scan's corruption seed derives from it.
        sigma, voting, val_scenes, device: as `evaluate_model`.
        clean: the model's clean `EvalResult` when already computed (else scored here).
        write: write ``<run>/robustness.json``.
    """
    _check_entries(entries)
    torch_device = resolve_device(device, 0)
    model, info = load_segmentation(model_path, map_location=torch_device)
    index = load_scan_index(data_dir)
    if index.class_names != info.class_names:
        raise TrainerError(f"{data_dir} labels {list(index.class_names)}, the model predicts {list(info.class_names)}")
    scenes = validation_scenes(index, list(val_scenes) if val_scenes is not None else info.data.get("val_scenes", []))
    val = time_ordered([r for r in index.scans if r.scene in scenes])
    if voting and voting_unavailable(index) is not None:  # no poses: scored without voting, as evaluate does
        logger.warning("robustness: %s", voting_unavailable(index))
        voting = False
    sigmas = [float(sigma)] if voting else []
    reader = ScanReader(index)
    if clean is None:
        clean, _ = score_scans(val, Predictions(model, reader, torch_device), index.num_classes, sigmas, float(sigma))
    results, seconds, derived = _score_corruptions(model, torch_device, reader, val, entries,
                                                   num_classes=index.num_classes, sigmas=sigmas, sigma=float(sigma),
                                                   seed=seed)
    reference_results = None
    if reference is not None:
        reference_results = _reference_results(reference, model_path, results, data_dir, entries, seed=seed,
                                               sigma=sigma, voting=voting, val_scenes=scenes, device=device)
    result = RobustnessResult(
        clean=(clean.miou, clean.voted_miou), results=results,
        scores=_scores(results, (clean.miou, clean.voted_miou), reference_results, entries),
        reference=Path(reference) if reference is not None else None, derived_rings=derived, seconds=seconds,
    )
    if write:
        result.path = write_robustness_json(
            _run_dir(model_path) / ROBUSTNESS.file, result, model=Path(model_path), data=Path(data_dir), seed=seed,
            sigma=float(sigma) if voting else None, val_scenes=scenes, dataset=index.dataset,
        )
    return result


def _score_corruptions(
    model: SegmentationModel, device: torch.device, reader: ScanReader, val: Sequence[ScanRef],
    entries: Sequence[tuple[str, str]], *, num_classes: int, sigmas: list[float], sigma: float, seed: int,
) -> tuple[dict[tuple[str, str], tuple[float, float | None]], dict[tuple[str, str], float], bool]:
    """Score ``model`` on the validation scans ``val`` read through each (corruption, severity) of ``entries``.

    Returns:
        ((corruption, severity) -> (mIoU without voting, with voting or None), the seconds each took,
        whether ring ids had to be derived from elevation bins).
    """
    results: dict[tuple[str, str], tuple[float, float | None]] = {}
    seconds: dict[tuple[str, str], float] = {}
    derived = False
    for name, severity in entries:
        tic = time.perf_counter()
        corrupted = CorruptedReader(reader, name, severity, seed=seed)
        scored, _ = score_scans(val, Predictions(model, corrupted, device), num_classes, sigmas, sigma)
        results[(name, severity)] = (scored.miou, scored.voted_miou)
        seconds[(name, severity)] = time.perf_counter() - tic
        derived = derived or corrupted.derived_rings
        logger.info("%s %s: mIoU %.2f%%%s (%.1f s)", name, severity, 100 * scored.miou,
                    f", with voting {100 * scored.voted_miou:.2f}%" if scored.voted_miou is not None else "",
                    seconds[(name, severity)])
    return results, seconds, derived


def _check_entries(entries: Sequence[tuple[str, str]]) -> None:
    """Refuse an empty list, an unknown corruption or an unknown severity before any model is loaded."""
    if not entries:
        raise CorruptionError("no corruption to evaluate; pass e.g. --corruptions all")
    for name, severity in entries:
        corruption(name)
        if severity not in SEVERITIES:
            raise CorruptionError(f"unknown severity {severity!r}; use one of {SEVERITIES}")


def _by_corruption(values: dict[tuple[str, str], tuple[float, float | None]], entries: Sequence[tuple[str, str]],
                   column: int) -> dict[str, list[float]] | None:
    grouped: dict[str, list[float]] = {}
    for key in entries:
        value = values[key][column]
        if value is None:
            return None
        grouped.setdefault(key[0], []).append(float(value))
    return grouped


def _scores(results: dict[tuple[str, str], tuple[float, float | None]], clean: tuple[float, float | None],
            reference: dict[tuple[str, str], tuple[float, float | None]] | None,
            entries: Sequence[tuple[str, str]]) -> dict[str, RobustnessScores]:
    scores: dict[str, RobustnessScores] = {}
    for column, key in enumerate(VOTING):
        miou = _by_corruption(results, entries, column)
        clean_miou = clean[column]
        if miou is None or clean_miou is None:
            continue
        ref = _by_corruption(reference, entries, column) if reference is not None else None
        scores[key] = summarize(miou, clean_miou, ref)
    return scores


def _reference_results(reference: str | os.PathLike[str], model_path: str | os.PathLike[str],
                       results: dict[tuple[str, str], tuple[float, float | None]], data_dir: str | os.PathLike[str],
                       entries: Sequence[tuple[str, str]], *, seed: int, sigma: float, voting: bool,
                       val_scenes: Sequence[str], device: str) -> dict[tuple[str, str], tuple[float, float | None]]:
    """The reference's mIoU on the same corrupted scans: the model's own ``results`` when the reference is
    the model itself (every CE is 1), else from its robustness.json when that matches, else evaluated now
    (and its robustness.json rewritten)."""
    ref_dir = _run_dir(reference)
    if ref_dir.resolve() == _run_dir(model_path).resolve():
        return results
    path = ref_dir / ROBUSTNESS.file
    if path.is_file():
        document = read_robustness_json(ref_dir)
        stored = {(r["corruption"], r["severity"]): (r["miou"], r["voted_miou"]) for r in document["results"]}
        same = (document.get("corruptions_version") == CORRUPTIONS_VERSION
                and document["data"] == str(Path(data_dir)) and document["seed"] == seed
                and document["sigma"] == (float(sigma) if voting else None)
                and list(document["val_scenes"]) == list(val_scenes))
        if same and all(key in stored for key in entries):
            logger.info("reference %s: scores read from %s", ref_dir, path)
            return {key: stored[key] for key in entries}
    logger.info("reference %s: evaluating it on the same corrupted scans", ref_dir)
    result = evaluate_robustness(ref_dir, data_dir, entries, seed=seed, sigma=sigma, voting=voting,
                                 val_scenes=val_scenes, device=device)
    return result.results


def _scores_json(scores: RobustnessScores) -> dict[str, Any]:
    return {"ce": scores.ce, "rr": scores.rr, "mce": scores.mce, "mrr": scores.mrr}


def write_robustness_json(path: Path, result: RobustnessResult, *, model: Path, data: Path, seed: int,
                          sigma: float | None, val_scenes: Sequence[str], dataset: str) -> Path:
    """Write ``robustness.json``: what was corrupted how, mIoU per (corruption, severity), CE/RR/mCE/mRR."""
    rows = []
    for (name, severity), (miou, voted) in result.results.items():
        entry = corruption(name)
        rows.append({"corruption": name, "column": entry.column, "severity": severity,
                     "params": dict(entry.levels[SEVERITIES.index(severity)]), "our_choice": severity in entry.chosen,
                     "miou": miou, "voted_miou": voted, "seconds": result.seconds.get((name, severity))})
    return ROBUSTNESS.write(path, {
        "model": str(model), "data": str(data),
        "dataset": dataset, "seed": seed, "sigma": sigma, "val_scenes": list(val_scenes),
        "corruptions_version": CORRUPTIONS_VERSION,
        "num_beams": num_beams(dataset), "rings": "derived from elevation bins" if result.derived_rings else "stored",
        "intensity_scale": intensity_scale(dataset),
        "clean": {"miou": result.clean[0], "voted_miou": result.clean[1]},
        "reference": str(result.reference) if result.reference is not None else None,
        "results": rows,
        "metrics": {key: _scores_json(scores) for key, scores in result.scores.items()},
    })


def read_robustness_json(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``robustness.json`` of a run folder, format-checked."""
    return ROBUSTNESS.read(run_dir, make=lambda: f"run `{evaluate_command(run_dir, '--corruptions', 'all')}`",
                           remake=lambda: f"evaluate again: `{evaluate_command(run_dir, '--corruptions', 'all')}`")


def format_robustness(result: RobustnessResult) -> str:
    """A short text summary (percent): clean, each corruption and severity, CE/RR, mCE/mRR."""
    def pct(value: float | None) -> str:
        return "—" if value is None else f"{100 * value:.2f}"

    lines = [f"clean mIoU: {pct(result.clean[0])} / {pct(result.clean[1])} (without / with voting)"]
    for (name, severity), (miou, voted) in result.results.items():
        lines.append(f"{name} {severity}: {pct(miou)} / {pct(voted)}")
    for key, scores in result.scores.items():
        ce = ", ".join(f"{n} {pct(v)}" for n, v in scores.ce.items()) if scores.ce else "—"
        rr = ", ".join(f"{n} {pct(v)}" for n, v in scores.rr.items())
        lines.append(f"{key.replace('_', ' ')}: mCE {pct(scores.mce)}, mRR {pct(scores.mrr)}; CE {ce}; RR {rr}")
    if result.reference is None:
        lines.append("no --reference: CE and mCE need a reference run")
    else:
        lines.append(f"CE reference: {result.reference}")
    if result.derived_rings:
        lines.append("ring ids derived from elevation bins (the data stores none)")
    if result.path is not None:
        lines.append(f"wrote {result.path}")
    return "\n".join(lines)
