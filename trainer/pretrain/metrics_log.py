"""``<run>/metrics.csv``: one row every ``run.log_every`` steps, appended and flushed at once.

Columns: step, epoch, lr, loss_spatial, loss_d2s, loss_itl, loss_ctl, loss_total, samples_per_s,
data_wait_share. Loss columns are means over the steps since the previous row, averaged over the
DDP ranks; a switched-off term's column is empty. ``samples_per_s`` counts every rank's samples;
``data_wait_share`` is the share of the window's wall time spent waiting for the loader.

On resume, rows logged after the checkpoint's step (written before a crash) are dropped, so the file
reads as one uninterrupted run.
"""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

from superflow.trainer.pretrain.objectives import TERMS

COLUMNS = ("step", "epoch", "lr", *(f"loss_{t}" for t in TERMS), "loss_total", "samples_per_s", "data_wait_share")


class MetricsLog:
    """Appends rows to a metrics CSV (rank 0 only).

    Args:
        path: the CSV file (created with a header if absent).
        resume_step: on resume, drop existing rows with a step above this one; None starts afresh.
    """

    def __init__(self, path: Path, *, resume_step: int | None = None) -> None:
        self.path = path
        if resume_step is None or not path.is_file():
            _write_rows(path, [])
        else:
            with path.open(newline="", encoding="utf-8") as handle:
                kept = [row for row in csv.DictReader(handle) if int(row["step"]) <= resume_step]
            _write_rows(path, kept)

    def append(self, row: dict[str, float | int | None]) -> None:
        """Add one row; unknown keys are an error (a typo would otherwise vanish)."""
        unknown = set(row) - set(COLUMNS)
        if unknown:
            raise KeyError(f"metrics row has unknown columns {sorted(unknown)}; known: {COLUMNS}")
        with self.path.open("a", newline="", encoding="utf-8") as handle:
            csv.DictWriter(handle, COLUMNS).writerow({k: _cell(row.get(k)) for k in COLUMNS})


def _cell(value: float | int | None) -> str:
    if value is None:
        return ""
    return str(value) if isinstance(value, int) else f"{value:.6g}"


def _write_rows(path: Path, rows: list[dict[str, str]]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


class WindowMeter:
    """Running means of the loss terms, throughput and data-wait share since the last `reset`."""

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

    def means(self) -> dict[str, float]:
        """Mean of each loss term over the window."""
        return {k: v / max(self.steps, 1) for k, v in self.sums.items()}

    def rates(self, world_size: int) -> tuple[float, float]:
        """(samples per second over all ranks, share of wall time waiting for data)."""
        elapsed = max(time.perf_counter() - self.start, 1e-9)
        return self.samples * world_size / elapsed, min(self.wait_s / elapsed, 1.0)
