"""Run one unit: its pretraining (resumed or restarted cleanly), then each of its cells' probe and
evaluation, leaving every folder in a state the next call recognises.

A unit folder ``OUT/<row>/seed-<s>/``::

    request.json        the unit's request (plan.py), written before anything else
    pretrain/           the `superflow-train pretrain` run folder (backbone.pt when finished)
    pretrain.json       steps, losses, seconds and peak memory of the pretraining
    lp/, finetune-F/    the cells: request.json, config.yaml, metrics.csv, model.pt, eval.json, result.json

Resume rules: a cell with ``result.json``, ``model.pt`` and ``eval.json`` whose request matches is
finished and left untouched. A pretraining with checkpoints but no ``backbone.pt`` resumes from its
newest checkpoint (the loop continues exactly); one without a checkpoint restarts in an emptied
folder. A probe without ``model.pt`` restarts in an emptied folder (probes keep no checkpoints and are
short); one with ``model.pt`` but no ``eval.json`` is only evaluated.

Peak memory of the pretraining: ``torch.cuda.max_memory_allocated`` on a GPU; on a CPU the process'
peak resident set size (`resource.getrusage`), which includes the interpreter and torch (~0.3 GB) and
is the pretraining's own because each unit runs in a fresh process (`runner.py`).
"""

from __future__ import annotations

import json
import logging
import resource
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from superflow.trainer.ablate.plan import CellSpec, UnitSpec
from superflow.trainer.atomic import atomic_write_json
from superflow.trainer.errors import AblationError

logger = logging.getLogger(__name__)

REQUEST_FILE = "request.json"
RESULT_FILE = "result.json"
PRETRAIN_FILE = "pretrain.json"
RESULT_FORMAT = "superflow.ablate.cell"
RESULT_VERSION = 1


@dataclass(frozen=True)
class UnitOutcome:
    """What one call did: the cells it ran and the ones it found finished."""

    key: str
    ran: tuple[str, ...]
    finished_before: tuple[str, ...]
    seconds: float


def cell_finished(cell: CellSpec) -> bool:
    """Whether the cell's folder holds its final artifacts for this very request.

    Raises:
        AblationError: the folder holds another request.
    """
    if not check_request(cell.folder, cell.request):
        return False
    return all((cell.folder / name).is_file() for name in (RESULT_FILE, "model.pt", "eval.json"))


def check_request(folder: Path, request: dict[str, Any]) -> bool:
    """True when ``folder/request.json`` exists and equals ``request``; False when there is none.

    Raises:
        AblationError: it exists and differs (naming up to five differing keys).
    """
    path = folder / REQUEST_FILE
    if not path.is_file():
        return False
    stored = json.loads(path.read_text(encoding="utf-8"))
    if stored == request:
        return True
    keys = _differences(stored, request)
    raise AblationError(
        f"{folder} was run with another config ({', '.join(keys[:5]) or 'format'} differ); it is left as it is: "
        "pass another --out, or delete that folder to run it with this grid"
    )


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _differences(a.get(k), b.get(k), f"{prefix}{k}.")]
    return [] if a == b else [prefix.rstrip(".")]


def _claim(folder: Path, request: dict[str, Any]) -> None:
    """Check or write the folder's request (before the folder holds anything else)."""
    if not check_request(folder, request):
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_json(request, folder / REQUEST_FILE)


def run_unit(unit: UnitSpec) -> UnitOutcome:
    """Pretrain (if needed) and run every unfinished cell of ``unit``, holding the unit folder's lock:
    two ablate commands handed the same unit (overlapping ``--cell`` or ``--only`` on one --out) do not
    both write it; the second fails that unit with an OutputLockedError naming the first."""
    from superflow.schemas.lock import output_lock

    tic = time.perf_counter()
    torch.set_num_threads(unit.threads)
    with output_lock(unit.folder):
        _claim(unit.folder, unit.request)
        finished = [cell_finished(cell) for cell in unit.cells]
        todo = [cell for cell, end in zip(unit.cells, finished) if not end]
        done = tuple(cell.folder.name for cell, end in zip(unit.cells, finished) if end)
        if not todo:
            logger.info("%s: every cell finished before, nothing to do", unit.key)
            return UnitOutcome(unit.key, (), done, time.perf_counter() - tic)
        init, pretraining = ("random", {}) if unit.config is None else _pretrain(unit)
        for cell in todo:
            _run_cell(cell, init, pretraining)
    return UnitOutcome(unit.key, tuple(c.folder.name for c in todo), done, time.perf_counter() - tic)


def _pretrain(unit: UnitSpec) -> tuple[str, dict[str, Any]]:
    """The unit's backbone.pt (pretraining it now, resumed or from scratch, if needed) and its record."""
    from superflow.trainer.pretrain.checkpoint import latest_checkpoint
    from superflow.trainer.pretrain.distributed import resolve_device
    from superflow.trainer.pretrain.loop import pretrain

    if unit.config is None or unit.data is None:
        raise AblationError(f"{unit.key}: a random-init unit has no pretraining")
    run, record_path = unit.folder / "pretrain", unit.folder / PRETRAIN_FILE
    backbone = run / "backbone.pt"
    if backbone.is_file():
        record = json.loads(record_path.read_text(encoding="utf-8")) if record_path.is_file() else {}
        return str(backbone), record
    resume = latest_checkpoint(run) is not None if run.is_dir() else False
    if run.exists() and not resume:
        shutil.rmtree(run)  # killed before its first checkpoint: nothing to keep
    device = resolve_device(unit.config.run.device, 0)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    logger.info("%s: %s pretraining on %s", unit.key, "resuming" if resume else "starting", unit.data)
    tic = time.perf_counter()
    result = pretrain(unit.config, unit.data, run, resume=resume)
    record = {
        "steps": result.steps, "losses": result.losses, "seconds": time.perf_counter() - tic, "resumed": resume,
        **peak_memory(device),
    }
    atomic_write_json(record, record_path)
    return str(result.backbone), record


def peak_memory(device: torch.device) -> dict[str, Any]:
    """``{"peak_memory_bytes", "memory_kind"}``: CUDA max allocated, or this process' peak RSS."""
    if device.type == "cuda":
        return {"peak_memory_bytes": int(torch.cuda.max_memory_allocated(device)), "memory_kind": "cuda_max_allocated"}
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    scale = 1 if sys.platform == "darwin" else 1024  # bytes on macOS, KiB on Linux
    return {"peak_memory_bytes": int(rss * scale), "memory_kind": "process_max_rss"}


def _run_cell(cell: CellSpec, init: str, pretraining: dict[str, Any]) -> None:
    """Train (unless model.pt is there), evaluate (unless eval.json is there), then write result.json."""
    from superflow.trainer.downstream.evaluate import DEFAULT_SIGMA, evaluate_model
    from superflow.trainer.downstream.train import train_downstream

    _claim(cell.folder, cell.request)
    model, scores = cell.folder / "model.pt", cell.folder / "eval.json"
    tic = time.perf_counter()
    if not model.is_file():
        _empty(cell.folder, keep=REQUEST_FILE)
        logger.info("%s: %s from %s", cell.folder, cell.mode, init)
        train_downstream(cell.config, cell.data, cell.folder, mode=cell.mode, init=init, split_file=cell.split_file)
    trained = time.perf_counter() - tic
    if not scores.is_file():
        evaluate_model(model, cell.data, sigma=DEFAULT_SIGMA, voting=True, device=cell.config.run.device)
    document = json.loads(scores.read_text(encoding="utf-8"))
    atomic_write_json({
        "format": RESULT_FORMAT, "format_version": RESULT_VERSION, "request": cell.request,
        "miou": (document.get("without_voting") or {}).get("miou"),
        "voted_miou": (document.get("with_voting") or {}).get("miou"),
        "pretrain": pretraining, "train_seconds": trained, "seconds": time.perf_counter() - tic,
    }, cell.folder / RESULT_FILE)


def _empty(folder: Path, *, keep: str) -> None:
    """Remove everything in ``folder`` but ``keep`` (a half-finished probe restarts from nothing)."""
    for path in folder.iterdir():
        if path.name == keep:
            continue
        shutil.rmtree(path) if path.is_dir() else path.unlink()
