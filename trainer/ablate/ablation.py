"""`run_ablation`: plan the grid, run the selected units, collect every finished cell into the table.

The output folder::

    OUT/plan.json                 the rows as resolved: overrides, data, requirements, skips, shared cells
    OUT/label_splits.json         the label-fraction splits every probe uses (drawn once, before any job)
    OUT/<row>/seed-<s>/...        the units and their cells (`cell.py`)
    OUT/ablation.md / .json / .png    the table (`table.py`, `plot.py`)

Spreading the work: every call with the same grid and options computes the same plan, so jobs on
other machines or GPUs can each take a share (``cell=(I, N)``: every N-th unit from I; or ``only``:
some rows) into one shared OUT, or into their own OUT folders copied together afterwards; a last call
with ``report_only`` collects whatever is finished. Nothing here schedules: ``jobs`` worker processes
of `concurrent.futures` run the selected units (`runner.py`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from superflow.trainer.ablate.cell import cell_finished
from superflow.trainer.ablate.plan import AblationSettings, Plan, make_plan, select_units
from superflow.trainer.ablate.plot import PLOT_FILE, plot_table
from superflow.trainer.ablate.runner import RunSummary, run_units
from superflow.trainer.ablate.table import RowResult, collect, write_table
from superflow.trainer.atomic import atomic_write_json

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AblationReport:
    """The table's text and files, what ran, and every row's results."""

    text: str
    markdown: Path
    document: Path
    plot: Path | None
    summary: RunSummary
    results: list[RowResult]


def run_ablation(settings: AblationSettings, *, cell: tuple[int, int] | None = None, only: tuple[str, ...] = (),
                 jobs: int = 1, report_only: bool = False) -> AblationReport:
    """Run the grid's selected, unfinished cells (none with ``report_only``), then write the table."""
    plan = make_plan(settings)
    summary = RunSummary((), {})
    if not report_only:
        selected = select_units(plan, cell=cell, only=only)
        # Checked here, so a finished unit costs no worker process and its folders are not even opened for writing.
        units = [u for u in selected if not all(cell_finished(c) for c in u.cells)]
        settings.out.mkdir(parents=True, exist_ok=True)
        _write_plan(plan)
        logger.info("ablation %s: %d of %d selected units to run (%d jobs)", settings.grid.name, len(units),
                    len(selected), jobs)
        if units:
            prepare_splits(plan)
        summary = run_units(units, jobs=jobs, threads=settings.threads)
    results = collect(plan)
    text, markdown, document = write_table(plan, results)
    png = plot_table(results, settings.probes, settings.out / PLOT_FILE,
                     title=f"ablation {settings.grid.name}: {settings.seeds} seeds", fraction=settings.fraction)
    return AblationReport(text, markdown, document, png, summary, results)


def prepare_splits(plan: Plan) -> None:
    """Draw ``OUT/label_splits.json`` for every fraction the probes use, before jobs start (no two
    processes draw it at once; the draw is deterministic, so a job elsewhere draws the same file).

    The file holds the paper's fractions and the first one asked for, so the fine-tuning fraction,
    which may be another, is drawn first; linear probing's 1.0 is one of the paper's.
    """
    from superflow.trainer.downstream.scans import load_scan_index
    from superflow.trainer.downstream.selection import select_scans
    from superflow.trainer.eval.splits import DEFAULT_FRACTIONS

    cells = [c for u in plan.units.values() for c in u.cells]
    if not cells:
        return
    index = load_scan_index(cells[0].data)
    keys = {(c.config.data.val_scenes, c.config.data.fraction, c.config.data.split_seed): c.split_file for c in cells}
    for (scenes, fraction, seed), split_file in sorted(keys.items(), key=lambda item: item[0][1] in DEFAULT_FRACTIONS):
        select_scans(index, val_scenes=scenes, fraction=fraction, split_file=split_file, seed=seed)


def _write_plan(plan: Plan) -> None:
    rows = [{
        "name": p.row.name, "label": p.row.title, "init": p.row.init, "pretrain": list(p.row.pretrain),
        "probe": list(p.row.probe), "data": str(p.row.data or plan.settings.data), "requires": list(p.row.requires),
        "needs": p.row.needs or None, "voting": p.row.voting, "skip": p.skip, "cells_of": p.owner or None,
    } for p in plan.rows]
    s = plan.settings
    atomic_write_json({
        "grid": s.grid.name, "description": s.grid.description, "seeds": s.seeds, "probes": list(s.probes),
        "fraction": s.fraction, "data": str(s.data), "base": {
            "preset_pretrain": list(s.preset.pretrain), "preset_linear_probe": list(s.preset.linear_probe),
            "preset_finetune": list(s.preset.finetune), "grid_pretrain": list(s.grid.pretrain),
            "grid_probe": list(s.grid.probe), "pretrain_config": str(s.pretrain_yaml) if s.pretrain_yaml else None,
            "probe_config": str(s.probe_yaml) if s.probe_yaml else None, "pretrain_set": list(s.pretrain_set),
            "probe_set": list(s.probe_set)},
        "rows": rows,
    }, s.out / "plan.json")
