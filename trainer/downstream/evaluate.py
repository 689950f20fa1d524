"""`evaluate_model`: per-class IoU and mIoU on every point of the validation scans, with and without
temporal voting (paper Sec. 4.4, Algorithm 1).

Every point is scored: a scan is voxelised, the network predicts per voxel, and the voxel predictions
are mapped back to the points through the voxelisation inverse index (points sharing a voxel share its
prediction). Points labelled 0 (ignore) are not counted. Counts are summed over all validation scans
before dividing (`trainer.eval.metrics.SegmentationMeter`).

Temporal voting: the softmax probabilities of scan t and of its t-1 / t+1 scans (the prev/next tokens of
frames.parquet; a neighbour may be a training scan: only its prediction is used, never its labels) are
moved into the global frame with each scan's own ``global_from_lidar`` (`to_global`), and
`temporal_voting` averages, for every point of t, the probabilities of its nearest t-1 and t+1 points
closer than sigma. A scene's first and last scans vote with one neighbour. A folder whose dataset has no
poses (a scans folder with attr ``poses`` = ``none``: `ScanIndex.has_poses`) cannot vote: its stored
``global_from_lidar`` is the identity, and the neighbours' points would be matched in frames that do not
line up. It is scored without voting only, and the result, eval.json (``voting_unavailable``) and the
printed summary say why (`voting_unavailable`).

Default sigma (``DEFAULT_SIGMA`` = 0.3 m), chosen by a sweep on the synthetic validation scene of
``make demo`` (the world's last scene: 20 scans, 330,827 points, 16 classes; 1/4-width MinkUNet-18 on
0.2 m voxels, linear probes; measured 2026-12-13). mIoU in %:

    sigma (m)        none    0.1    0.2    0.3    0.5    1.0
    pretrained LP   28.86  30.42  30.55  30.45  29.93  29.11
    random-init LP  13.05  12.87  12.86  12.93  12.89  12.64

0.2 and 0.3 m tie (mean over both probes 21.71 vs 21.69); 0.3 m is kept because sparser scans want
more: on the 2-scene tiny world of the guard test (2-degree azimuth steps, ~5k points a scan) voting
gains grow up to 1.0 m (pretrained 20.41 -> 20.78 / 21.32 / 21.43 at 0.1 / 0.3 / 1.0 m). Voting helps
a model whose errors are temporally inconsistent (the pretrained probe, +1.6) and cannot fix a
near-constant one (the random-init probe).

Reproduce with ``superflow-train evaluate --data D --model RUN --sweep 0.1,0.2,0.3,0.5,1.0``.

Outputs: ``<run>/eval.json`` (layout: `write_eval_json`) and ``<run>/eval_bev.npz`` (one validation
scan: xyz in its LiDAR frame, label, prediction without and with voting) for `report`.
"""

from __future__ import annotations

import logging
import math
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ConfigError
from superflow.trainer.documents import EVAL
from superflow.trainer.downstream.batching import collate_scans
from superflow.trainer.downstream.checkpoint import MODEL_FILE, SegmentationInfo, load_segmentation
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import Scan, ScanIndex, ScanReader, ScanRef, load_scan_index
from superflow.trainer.downstream.selection import time_ordered, validation_scenes
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.metrics import SegmentationMeter
from superflow.trainer.eval.portions import portion_label
from superflow.trainer.eval.voting import temporal_voting, to_global
from superflow.trainer.pretrain.distributed import resolve_device

logger = logging.getLogger(__name__)

DEFAULT_SIGMA = 0.3
BEV_FILE = "eval_bev.npz"
_CACHED_SCANS = 4  # t-1, t, t+1 and one spare: validation scans are visited in time order


@dataclass(frozen=True, eq=False)
class ScanPrediction:
    """The network's output on one scan and what scoring it needs.

    Attributes:
        scan: the scan as read.
        probs: (N, C) float32 softmax probabilities (column j = class j + 1).
        xyz_global: (N, 3) float64 points in the global frame.
    """

    scan: Scan
    probs: NDArray[np.float32]
    xyz_global: NDArray[np.float64]


@dataclass
class EvalResult:
    """Scores of one evaluation (IoU fractions in [0, 1]; per-class arrays over classes 1..C).

    Attributes:
        miou, iou: without voting.
        voted_miou, voted_iou: with temporal voting at ``sigma`` (None with voting off).
        sweep: sigma -> mIoU with voting, for every swept sigma.
        num_scans, num_points, num_labelled: scans and points scored.
        mean_votes: mean of n (1 + neighbours used) over the points, with voting on.
        path: the eval.json written (None when not written).
        voting_unavailable: why voting was asked for but not done (the data has no poses), else None.
    """

    miou: float
    iou: NDArray[np.float64]
    voted_miou: float | None
    voted_iou: NDArray[np.float64] | None
    sigma: float
    sweep: dict[float, float] = field(default_factory=dict)
    num_scans: int = 0
    num_points: int = 0
    num_labelled: int = 0
    mean_votes: float | None = None
    class_names: tuple[str, ...] = ()
    path: Path | None = None
    voting_unavailable: str | None = None


def predict_scan(model: SegmentationModel, scan: Scan, device: torch.device) -> NDArray[np.float32]:
    """(N, C) float32 softmax probabilities of every point of one scan (eval mode, no augmentation)."""
    batch = collate_scans([scan]).to(device)
    model.eval()
    with torch.no_grad():
        logits = model(batch.xyz, batch.intensity, batch.offsets)
    return torch.softmax(logits.float(), dim=1).cpu().numpy()


class ReadsScans(Protocol):
    """What predictions read scans through: a `ScanReader`, or one that corrupts what it reads."""

    def read(self, token: str) -> Scan: ...


class Predictions:
    """Predictions by token, computed on first use; the last few are kept (scans come in time order)."""

    def __init__(self, model: SegmentationModel, reader: ReadsScans, device: torch.device) -> None:
        self.model, self.reader, self.device = model, reader, device
        self._cache: OrderedDict[str, ScanPrediction] = OrderedDict()

    def get(self, token: str) -> ScanPrediction:
        if token in self._cache:
            self._cache.move_to_end(token)
            return self._cache[token]
        scan = self.reader.read(token)
        prediction = ScanPrediction(scan, predict_scan(self.model, scan, self.device),
                                    to_global(scan.xyz, scan.global_from_lidar))
        self._cache[token] = prediction
        if len(self._cache) > _CACHED_SCANS:
            self._cache.popitem(last=False)
        return prediction


def _check_sigmas(sigma: float, sweep: Sequence[float]) -> list[float]:
    sigmas = list(dict.fromkeys([float(sigma), *(float(s) for s in sweep)]))
    bad = [s for s in sigmas if not (math.isfinite(s) and s >= 0)]
    if bad:
        raise ConfigError(f"sigma must be a non-negative distance in metres; got {bad}")
    return sigmas


def voting_unavailable(index: ScanIndex) -> str | None:
    """Why temporal voting cannot run on ``index``'s scans (None when it can)."""
    if index.has_poses:
        return None
    return (f"cannot vote: {index.dataset} has no poses (its scans folder {index.root} records poses = "
            f"{index.poses!r}), so the t-1 / t+1 scans cannot be brought into scan t's frame; scored without voting")


def evaluate_model(
    model_path: str | os.PathLike[str],
    data_dir: str | os.PathLike[str],
    *,
    sigma: float = DEFAULT_SIGMA,
    voting: bool = True,
    sweep: Sequence[float] = (),
    val_scenes: Sequence[str] | None = None,
    device: str = "auto",
    write: bool = True,
) -> EvalResult:
    """Score a trained model on the validation scans of ``data_dir`` (see the module docstring).

    Args:
        model_path: ``<run>/model.pt`` (or the run folder).
        data_dir: the folder it was trained on (or another with the same classes).
        sigma: the voting distance threshold in metres.
        voting: also score with temporal voting.
        sweep: more sigmas to score with voting (recorded in ``sigma_sweep``).
        val_scenes: validation scenes; None = the ones recorded in model.pt.
        device: ``auto``, ``cpu``, ``cuda``...
        write: write ``eval.json`` and ``eval_bev.npz`` beside the model.
    """
    sigmas = _check_sigmas(sigma, sweep) if voting else []
    torch_device = resolve_device(device, 0)
    model, info = load_segmentation(model_path, map_location=torch_device)
    index = load_scan_index(data_dir)
    if index.class_names != info.class_names:
        raise TrainerError(f"{data_dir} labels {list(index.class_names)}, the model predicts {list(info.class_names)}")
    unavailable = voting_unavailable(index) if voting else None
    if unavailable is not None:
        logger.warning("%s", unavailable)
        sigmas = []
    scenes = validation_scenes(index, list(val_scenes) if val_scenes is not None else info.data.get("val_scenes", []))
    val = time_ordered([r for r in index.scans if r.scene in scenes])
    result, bev = score_scans(val, Predictions(model, ScanReader(index), torch_device), index.num_classes, sigmas, float(sigma))
    result.class_names = index.class_names
    result.voting_unavailable = unavailable
    logger.info("evaluated %d scans (%d points): mIoU %.2f%%%s", len(val), result.num_points, 100 * result.miou,
                f", with voting {100 * result.voted_miou:.2f}% (sigma {sigma} m)" if result.voted_miou is not None else "")
    if write:
        run_dir = Path(model_path) if Path(model_path).is_dir() else Path(model_path).parent
        result.path = write_eval_json(run_dir / EVAL.file, result, info, model_path=Path(model_path),
                                      data_dir=Path(data_dir), val_scenes=scenes, dataset=index.dataset)
        if bev is not None:
            write_bev(run_dir / BEV_FILE, *bev)
    return result


def score_scans(val: Sequence[ScanRef], predictions: Predictions, num_classes: int, sigmas: list[float],
                sigma: float) -> tuple[EvalResult, tuple[Scan, NDArray[np.int64], NDArray[np.int64]] | None]:
    """Score the validation scans in time order; also returns the middle scan's (scan, pred, voted pred)."""
    plain = SegmentationMeter(num_classes + 1, ignore_index=0)
    voted = {s: SegmentationMeter(num_classes + 1, ignore_index=0) for s in sigmas}
    votes_sum, points, bev = 0, 0, None
    for position, ref in enumerate(val):
        current = predictions.get(ref.token)
        label = current.scan.label.astype(np.int64)
        pred = current.probs.argmax(axis=1) + 1
        plain.update(pred, label)
        points += label.size
        voted_pred = pred
        for s in sigmas:
            labels, votes = vote_labels(current, ref, predictions, s)
            voted[s].update(labels, label)
            if s == sigma:
                voted_pred, votes_sum = labels, votes_sum + int(votes.sum())
        if position == len(val) // 2:
            bev = (current.scan, pred, voted_pred)
    main = voted.get(sigma)
    result = EvalResult(
        miou=plain.miou(), iou=plain.iou()[1:],
        voted_miou=main.miou() if main is not None else None,
        voted_iou=main.iou()[1:] if main is not None else None,
        sigma=sigma, sweep={s: voted[s].miou() for s in sigmas},
        num_scans=len(val), num_points=points, num_labelled=plain.num_points,
        mean_votes=votes_sum / points if main is not None and points else None,
    )
    return result, bev


def vote_labels(current: ScanPrediction, ref: ScanRef, predictions: Predictions, sigma: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(labels 1..C, votes n) of scan t after temporal voting with its t-1 / t+1 scans."""
    prev = predictions.get(ref.prev_token) if ref.prev_token is not None else None
    nxt = predictions.get(ref.next_token) if ref.next_token is not None else None
    voted = temporal_voting(
        probs_t=current.probs, xyz_t=current.xyz_global,
        probs_prev=prev.probs if prev else None, xyz_prev=prev.xyz_global if prev else None,
        probs_next=nxt.probs if nxt else None, xyz_next=nxt.xyz_global if nxt else None,
        sigma=sigma,
    )
    return np.asarray(voted.labels, dtype=np.int64) + 1, voted.votes


def format_result(result: EvalResult) -> str:
    """A short text summary: mIoU with and without voting, the sweep, and per-class IoU (in %)."""
    lines = [f"{result.num_scans} validation scans, {result.num_points} points ({result.num_labelled} labelled)",
             f"mIoU without voting: {100 * result.miou:.2f}"]
    if result.voted_miou is not None:
        lines.append(f"mIoU with temporal voting (sigma {result.sigma:g} m): {100 * result.voted_miou:.2f} "
                     f"(mean votes per point {result.mean_votes or 0:.2f})")
    if result.voting_unavailable is not None:
        lines.append(f"temporal voting: {result.voting_unavailable}")
    if len(result.sweep) > 1:
        lines.append("sigma sweep: " + ", ".join(f"{s:g} m {100 * m:.2f}" for s, m in sorted(result.sweep.items())))
    names = result.class_names or tuple(str(i + 1) for i in range(result.iou.size))
    cells = [f"{n} {100 * v:.1f}" if math.isfinite(v) else f"{n} —" for n, v in zip(names, result.iou)]
    lines.append("IoU: " + ", ".join(cells))
    if result.path is not None:
        lines.append(f"wrote {result.path}")
    return "\n".join(lines)


def _nan_to_none(value: float) -> float | None:
    return None if value is None or math.isnan(value) else float(value)


def write_eval_json(path: Path, result: EvalResult, info: SegmentationInfo, *, model_path: Path, data_dir: Path,
                    val_scenes: Sequence[str], dataset: str) -> Path:
    """Write ``eval.json``: scores (IoU fractions, null where a class never occurs) plus what was scored.

    ``dataset`` (frames.parquet's name, e.g. ``semantickitti``), ``portion`` (``1%``, ``Half``...) and
    ``voting_unavailable`` (why ``with_voting`` is null although voting was asked for) place the run in
    `report`'s tables; older files lack them.
    """
    names = list(info.class_names)

    def scores(miou: float | None, iou: NDArray[np.float64] | None) -> dict[str, Any] | None:
        if miou is None or iou is None:
            return None
        return {"miou": _nan_to_none(miou), "iou": {n: _nan_to_none(v) for n, v in zip(names, iou)}}

    return EVAL.write(path, {
        "model": str(model_path), "data": str(data_dir), "mode": info.mode,
        "fraction": info.data.get("fraction"), "dataset": dataset,
        "portion": info.data.get("portion") or _portion_of(info.data.get("fraction")),
        "init": dict(info.init.__dict__), "demo_teacher": info.init.demo_teacher,
        "class_names": names, "val_scenes": list(val_scenes), "num_scans": result.num_scans,
        "num_points": result.num_points, "num_labelled_points": result.num_labelled,
        "without_voting": scores(result.miou, result.iou),
        "with_voting": scores(result.voted_miou, result.voted_iou),
        "sigma": result.sigma if result.voted_miou is not None else None,
        "mean_votes": result.mean_votes,
        "sigma_sweep": [{"sigma": s, "miou": _nan_to_none(m)} for s, m in sorted(result.sweep.items())],
        "voting_unavailable": result.voting_unavailable,
    })


def _portion_of(fraction: object) -> str | None:
    return portion_label(float(fraction)) if isinstance(fraction, (int, float)) else None


def read_eval_json(run_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``eval.json`` of a run folder, format-checked."""
    hint = "" if (Path(run_dir) / MODEL_FILE).is_file() else " (and no model.pt: train it first)"
    return EVAL.read(run_dir, make=lambda: f"run `{evaluate_command(run_dir)}`{hint}",
                     remake=lambda: f"re-run `{evaluate_command(run_dir)}`")


def evaluate_command(run_dir: str | os.PathLike[str], *extra: str) -> str:
    """The ``superflow-train evaluate`` command (plus ``extra`` arguments) that scores a run: its data
    folder as model.pt records it (``--data D`` when model.pt is missing or unreadable)."""
    data = "D"
    try:
        record = torch.load(Path(run_dir) / MODEL_FILE, map_location="cpu", weights_only=True)
        data = str(record["data"]["root"])
    except Exception:  # noqa: BLE001 - a hint only: any unreadable model.pt leaves the placeholder
        logger.debug("no data folder recorded in %s", Path(run_dir) / MODEL_FILE)
    return " ".join(("superflow-train evaluate", "--data", data, "--model", str(run_dir), *extra))


def write_bev(path: Path, scan: Scan, pred: NDArray[np.int64], voted: NDArray[np.int64]) -> Path:
    """``eval_bev.npz``: one validation scan's xyz (LiDAR frame), labels and predictions (ids 1..C)."""
    with atomic_path(path) as tmp:
        with tmp.open("wb") as handle:
            np.savez_compressed(handle, token=np.array(scan.token), xyz=scan.xyz, label=scan.label,
                                pred=pred.astype(np.uint8), voted=voted.astype(np.uint8))
    return path
