"""`predict_folder`: a trained model's prediction for every point of every scan, in a benchmark's format.

The scans are predicted exactly as `evaluate` scores them (`downstream.evaluate`): each scan is
voxelised, the network predicts per voxel, and every point takes its voxel's class through the
voxelisation's inverse index; with ``voting``, the t-1 / t+1 scans vote as in Algorithm 1 (same sigma,
same neighbours). So a benchmark's own scorer on the written folder gives `evaluate`'s mIoU (a test
shows it with the nuscenes-devkit's `LidarSegEval`).

Which scans: every ok scan of the folder, or those of ``scenes``. A benchmark expects a prediction for
every scan of its split, so a scan the pipeline quarantined (no stored points) is refused up front,
naming it, rather than silently missing from the results.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.schemas import FRAMES, STATUS_OK, read_table
from superflow.schemas.errors import ConfigError
from superflow.schemas.progress import progress_bar
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.evaluate import Predictions, vote_labels
from superflow.trainer.downstream.scans import ScanIndex, ScanReader, ScanRef, load_scan_index
from superflow.trainer.downstream.selection import time_ordered
from superflow.trainer.errors import TrainerError
from superflow.trainer.predict.base import PredictContext
from superflow.trainer.predict.formats import prediction_format
from superflow.trainer.pretrain.distributed import resolve_device

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class PredictResult:
    """What `predict_folder` wrote.

    Attributes:
        format: the format's name; ``out``: the results folder.
        num_scans, num_points: scans and points predicted (every point of every scan).
        files: the prediction files, then the format's closing files (e.g. submission.json).
        voting: the temporal-voting sigma in metres (None: no voting).
    """

    format: str
    out: Path
    num_scans: int
    num_points: int
    files: tuple[Path, ...]
    voting: float | None


@dataclass(frozen=True)
class PredictOptions:
    """How to predict: temporal voting (``sigma`` metres, None = off), scenes (empty = all), where."""

    sigma: float | None = None
    scenes: tuple[str, ...] = ()
    dataroot: Path | None = None
    split: str | None = None
    meta: Mapping[str, bool] | None = None
    device: str = "auto"
    progress: bool = True


def predict_folder(model_path: str | os.PathLike[str], data_dir: str | os.PathLike[str], format_name: str,
                   out: str | os.PathLike[str], options: PredictOptions = PredictOptions()) -> PredictResult:
    """Write ``model_path``'s predictions of the scans of ``data_dir`` into ``out`` in format ``format_name``."""
    fmt = prediction_format(format_name)
    if options.sigma is not None and not (math.isfinite(options.sigma) and options.sigma >= 0):
        raise ConfigError(f"the voting sigma must be a non-negative distance in metres; got {options.sigma}")
    out_dir = _check_empty(Path(out))
    device = resolve_device(options.device, 0)
    model, info = load_segmentation(model_path, map_location=device)
    index = load_scan_index(data_dir)
    if index.class_names != info.class_names:
        raise TrainerError(f"{data_dir} labels {list(index.class_names)}, the model predicts {list(info.class_names)}")
    scans = select_scans(index, options.scenes)
    context = PredictContext(out=out_dir, index=index, dataroot=options.dataroot, split=options.split,
                             meta=dict(options.meta or {}))
    writer = fmt.open(context)  # refuses data, classes and options the format cannot take, before any file
    out_dir.mkdir(parents=True, exist_ok=True)
    predictions = Predictions(model, ScanReader(index), device)
    files, points = [], 0
    bar = progress_bar(total=len(scans), desc="predict", unit="scan", enabled=options.progress)
    for ref in scans:
        current = predictions.get(ref.token)
        if options.sigma is None:
            labels = current.probs.argmax(axis=1).astype(np.int64) + 1
        else:
            labels, _ = vote_labels(current, ref, predictions, options.sigma)
        files.append(writer.write(ref, current.scan, labels))
        points += labels.size
        bar.update(1)
    bar.close()
    files.extend(writer.close())
    logger.info("predicted %d scans (%d points) into %s (%s)", len(scans), points, out_dir, fmt.name)
    return PredictResult(fmt.name, out_dir, len(scans), points, tuple(files), options.sigma)


def select_scans(index: ScanIndex, scenes: Sequence[str]) -> list[ScanRef]:
    """The ok scans of ``scenes`` (all when empty), time-ordered; refuses unknown scenes and quarantined scans."""
    known = index.scenes()
    unknown = sorted(set(scenes) - set(known))
    if unknown:
        raise TrainerError(f"--scenes {unknown} are not scenes of {index.root}; it holds {sorted(known)}")
    wanted = set(scenes or known)
    rows = read_table(index.root / FRAMES.path, FRAMES, columns=("sample_token", "scene_name", "status")).to_pylist()
    missing = [r["sample_token"] for r in rows if r["scene_name"] in wanted and r["status"] != STATUS_OK]
    if missing:
        raise TrainerError(
            f"{len(missing)} scan(s) of these scenes were quarantined by the pipeline and have no points to predict "
            f"(e.g. {missing[:3]}; frames.parquet says why); a benchmark wants every scan of its split: repair them "
            "and re-run the pipeline, or leave their scenes out with --scenes"
        )
    return time_ordered([ref for ref in index.scans if ref.scene in wanted])


def _check_empty(out: Path) -> Path:
    """``out`` when it is new or an empty folder (a results folder holds one model's predictions only)."""
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TrainerError(f"--out {out} is not an empty folder; a results folder must hold one model's "
                           "predictions only: choose a new one")
    return out


def format_predict(result: PredictResult) -> str:
    """The command's closing lines: what was written where."""
    voting = f"temporal voting at sigma {result.voting:g} m" if result.voting is not None else "no temporal voting"
    lines = [f"{result.format}: {result.num_scans} scans, {result.num_points} points ({voting}) -> {result.out}"]
    lines.extend(f"wrote {p}" for p in result.files[result.num_scans:])
    return "\n".join(lines)

