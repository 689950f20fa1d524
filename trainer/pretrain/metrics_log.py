"""``<run>/metrics.csv``: one row every ``run.log_every`` steps, appended and flushed at once.

Columns: step, epoch, lr, loss_spatial, loss_d2s, loss_itl, loss_ctl, loss_total, samples_per_s,
data_wait_share. Loss columns are means over the steps since the previous row, averaged over the
DDP ranks; a switched-off term's column is empty. ``samples_per_s`` counts every rank's samples;
``data_wait_share`` is the share of the window's wall time spent waiting for the loader.

A window ends at every multiple of ``run.log_every``. A run that stops elsewhere (``run.max_steps``, or
the schedule's last step) logs the window so far without closing it, and every checkpoint stores each
rank's open window (its loss sums and step count). On resume, rows logged after the checkpoint's step
(written before a crash) are dropped, and so is the row of a window left open at that step: the
resumed run carries the stored sums on, so with ``run.log_every`` unchanged the file reads as one
uninterrupted run, loss for loss. ``samples_per_s`` and ``data_wait_share`` of a window that spans a
resume cover its resumed part only (wall time does not survive a restart).

TensorBoard: where the optional ``tensorboard`` package is installed (``pip install
'superflow[tensorboard]'``), every row is also written as scalars to event files in
``<run>/tensorboard/`` (tags ``loss/<term>`` and ``train/<column>``, x axis the step); on resume the
events after the checkpoint's step are purged as the CSV rows are. Without the package nothing is
written and nothing fails (`open_tensorboard` returns None). The downstream commands use the same.
"""

from __future__ import annotations

import csv
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from superflow.schemas.atomic import atomic_path
from superflow.trainer.pretrain.objectives import TERMS

logger = logging.getLogger(__name__)

TENSORBOARD_DIR = "tensorboard"

COLUMNS = ("step", "epoch", "lr", *(f"loss_{t}" for t in TERMS), "loss_total", "samples_per_s", "data_wait_share")


class MetricsLog:
    """Appends rows to a metrics CSV (rank 0 only).

    Args:
        path: the CSV file (created with a header if absent).
        resume_step: on resume, drop existing rows with a step above this one; None starts afresh.
        reopen: on resume, also drop the row at ``resume_step``: its window was left open there and the
            resumed run logs it again when it closes (see the module docstring).
    """

    def __init__(self, path: Path, *, resume_step: int | None = None, reopen: bool = False) -> None:
        self.path = path
        first_new = None if resume_step is None else resume_step + (0 if reopen else 1)
        self.tensorboard = open_tensorboard(path.parent, purge_step=first_new)
        if first_new is None or not path.is_file():
            _write_rows(path, [])
        else:
            with path.open(newline="", encoding="utf-8") as handle:
                kept = [row for row in csv.DictReader(handle) if int(row["step"]) < first_new]
            _write_rows(path, kept)

    def append(self, row: dict[str, float | int | None]) -> None:
        """Add one row; unknown keys are an error (a typo would otherwise vanish)."""
        unknown = set(row) - set(COLUMNS)
        if unknown:
            raise KeyError(f"metrics row has unknown columns {sorted(unknown)}; known: {COLUMNS}")
        with self.path.open("a", newline="", encoding="utf-8") as handle:
            csv.DictWriter(handle, COLUMNS).writerow({k: _cell(row.get(k)) for k in COLUMNS})
        if self.tensorboard is not None:
            self.tensorboard.add_row(row)

    def close(self) -> None:
        """Close the TensorBoard writer, if any (the CSV is closed after every row)."""
        if self.tensorboard is not None:
            self.tensorboard.close()


class TensorBoardLog:
    """Metrics rows as TensorBoard scalars; build it with `open_tensorboard`.

    Args:
        writer: a ``torch.utils.tensorboard.SummaryWriter``.
    """

    def __init__(self, writer: Any) -> None:
        self._writer = writer

    @property
    def log_dir(self) -> Path:
        return Path(self._writer.log_dir)

    def add_row(self, row: Mapping[str, float | int | None]) -> None:
        """Every numeric column but ``step`` as a scalar at ``row["step"]``, flushed at once."""
        step = int(row["step"])  # type: ignore[arg-type]
        for key, value in row.items():
            if key != "step" and value is not None:
                self._writer.add_scalar(scalar_tag(key), float(value), step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


def scalar_tag(column: str) -> str:
    """``loss_total`` -> ``loss/total``, ``lr`` -> ``train/lr``: one TensorBoard section for each."""
    if column.startswith("loss_"):
        return "loss/" + column.removeprefix("loss_")
    return "train/" + column


def open_tensorboard(run_dir: Path, *, purge_step: int | None = None) -> TensorBoardLog | None:
    """A writer to ``<run_dir>/tensorboard/``, or None where the ``tensorboard`` package is absent.

    Args:
        run_dir: the run folder.
        purge_step: on resume, the first step to write again: events at or after it in older files
            are dropped when TensorBoard loads them.
    """
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch.utils.tensorboard needs the tensorboard package, an optional extra
        logger.debug("tensorboard is not installed: no event files (pip install 'superflow[tensorboard]')")
        return None
    return TensorBoardLog(SummaryWriter(log_dir=str(run_dir / TENSORBOARD_DIR), purge_step=purge_step))


def _cell(value: float | int | None) -> str:
    if value is None:
        return ""
    return str(value) if isinstance(value, int) else f"{value:.6g}"


def _write_rows(path: Path, rows: list[dict[str, str]]) -> None:
    """Replace the CSV with a header and `rows`, atomically (a resume rewrites the kept rows)."""
    with atomic_path(path) as tmp:
        with tmp.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, COLUMNS)
            writer.writeheader()
            writer.writerows(rows)


class WindowMeter:
    """Running means of the loss terms, throughput and data-wait share since the last `reset`; `state`
    and `restore` carry the loss sums through a checkpoint."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.sums: dict[str, float] = {}
        self.steps = 0
        self.samples = 0
        self.wait_s = 0.0
        self.start = time.perf_counter()

    def update(self, losses: dict[str, float], *, samples: int, wait_s: float) -> None:
        for key, value in losses.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
        self.steps += 1
        self.samples += samples
        self.wait_s += wait_s

    def state(self) -> dict[str, Any]:
        """The window's loss sums and step count, as a checkpoint stores them."""
        return {"sums": dict(self.sums), "steps": self.steps}

    def restore(self, state: Mapping[str, Any] | None) -> None:
        """Start again from a `state` (None: an empty window); throughput counts from now."""
        self.reset()
        if state:
            self.sums = {str(k): float(v) for k, v in state["sums"].items()}
            self.steps = int(state["steps"])

    def means(self) -> dict[str, float]:
        """Mean of each loss term over the window."""
        return {k: v / max(self.steps, 1) for k, v in self.sums.items()}

    def rates(self, world_size: int) -> tuple[float, float]:
        """(samples per second over all ranks, share of wall time waiting for data)."""
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        return self.samples * world_size / elapsed, min(self.wait_s / elapsed, 1.0)
