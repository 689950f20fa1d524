"""Collect the finished cells of a plan and write the ablation table: ``OUT/ablation.md`` (printed),
``OUT/ablation.json`` (every per-seed value) and ``OUT/ablation.png`` (`plot.py`).

Scores are read from each cell's own ``eval.json`` (mIoU without voting, or with voting for rows that
vote); the peak memory from its unit's ``pretrain.json``. Per row and probe: mean ± sample std over
the finished seeds, Δ to the first row with results and to the previous one, each marked ``*`` when
beyond the seed spread (`stats.py`). Cells that are missing count as not there (``n`` says how many).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from superflow.schemas.atomic import atomic_path
from superflow.trainer.ablate.cell import PRETRAIN_FILE, cell_finished
from superflow.trainer.ablate.plan import Plan, PlannedRow
from superflow.trainer.ablate.stats import TEST_DESCRIPTION, Difference, Spread, difference, summarize
from superflow.trainer.atomic import atomic_write_json
from superflow.trainer.downstream.model import DEMO_TEACHER
from superflow.trainer.errors import AblationError

logger = logging.getLogger(__name__)

TABLE_FORMAT = "superflow.ablate.table"
TABLE_VERSION = 1
PROBE_TITLES = {"linear_probe": "LP", "finetune": "FT"}


def probe_title(mode: str, fraction: float) -> str:
    """``LP``, or ``FT 1%`` for a fine-tune at fraction 0.01."""
    return PROBE_TITLES[mode] if mode == "linear_probe" else f"{PROBE_TITLES[mode]} {fraction:.0%}"


@dataclass
class RowResult:
    """One row's per-seed scores (mIoU in %) by probe, peak memory per seed, teachers and notes."""

    planned: PlannedRow
    scores: dict[str, dict[int, float]] = field(default_factory=dict)
    memory: dict[int, int] = field(default_factory=dict)
    memory_kind: str = ""
    steps: dict[int, int] = field(default_factory=dict)
    teachers: set[str] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)

    def spread(self, mode: str) -> Spread | None:
        return summarize([self.scores.get(mode, {})[s] for s in sorted(self.scores.get(mode, {}))])


def collect(plan: Plan) -> list[RowResult]:
    """Every row's results from the cells that are finished (a folder of another config is a note)."""
    results = []
    for planned in plan.rows:
        result = RowResult(planned)
        if planned.skip is None:
            for seed in range(plan.settings.seeds):
                for mode in plan.settings.probes:
                    _read_cell(plan, planned, seed, mode, result)
        results.append(result)
    return results


def _read_cell(plan: Plan, planned: PlannedRow, seed: int, mode: str, result: RowResult) -> None:
    cell = plan.cell(planned, seed, mode)
    try:
        if not cell_finished(cell):
            return
    except AblationError as exc:
        result.notes.append(str(exc))
        return
    document = json.loads((cell.folder / "eval.json").read_text(encoding="utf-8"))
    scores = document.get("with_voting" if planned.row.voting else "without_voting") or {}
    if scores.get("miou") is None:
        result.notes.append(f"{cell.folder}: eval.json has no {'voted ' if planned.row.voting else ''}mIoU")
        return
    result.scores.setdefault(mode, {})[seed] = 100.0 * float(scores["miou"])
    result.teachers.add(str((document.get("init") or {}).get("teacher") or "random init"))
    record_path = cell.folder.parent / PRETRAIN_FILE
    if record_path.is_file():
        record = json.loads(record_path.read_text(encoding="utf-8"))
        if record.get("peak_memory_bytes") is not None:
            result.memory[seed] = int(record["peak_memory_bytes"])
            result.memory_kind = str(record.get("memory_kind", ""))
        result.steps[seed] = int(record.get("steps", 0))


def _comparisons(results: list[RowResult], mode: str) -> list[tuple[Difference | None, Difference | None]]:
    """(Δ to the first row with results, Δ to the previous row with results) per row."""
    first: Spread | None = None
    previous: Spread | None = None
    out = []
    for result in results:
        spread = result.spread(mode)
        if spread is None:
            out.append((None, None))
            continue
        out.append((difference(first, spread) if first is not None else None,
                    difference(previous, spread) if previous is not None else None))
        first = first or spread
        previous = spread
    return out


def _delta_text(diff: Difference | None) -> str:
    if diff is None:
        return "—"
    return f"{diff.delta:+.2f}{'*' if diff.beyond else ''}"


def format_table(plan: Plan, results: list[RowResult]) -> str:
    """The markdown table with its header and legend lines."""
    settings, probes = plan.settings, plan.settings.probes
    titles = [probe_title(m, settings.fraction) for m in probes]
    header = ["#", "Row", "n"] + [c for t in titles for c in (f"{t} mIoU", "Δ first", "Δ prev")] + ["Peak mem (GiB)"]
    comparisons = {mode: _comparisons(results, mode) for mode in probes}
    lines = [f"Ablation `{settings.grid.name}`: {settings.grid.description}".rstrip(": "), "",
             "| " + " | ".join(header) + " |", "| " + " | ".join(["-:", ":-", "-:"] + ["-:"] * (len(header) - 3)) + " |"]
    for position, result in enumerate(results):
        done = min((len(result.scores.get(m, {})) for m in probes), default=0)
        cells = [str(position + 1), result.planned.row.title, f"{done}/{settings.seeds}"]
        for mode in probes:
            spread = result.spread(mode)
            first, prev = comparisons[mode][position]
            if spread is None:
                cells += ["not run" if result.planned.skip else "—", "—", "—"]
                continue
            std = f" ± {spread.std:.2f}" if spread.std is not None else ""
            cells += [f"{spread.mean:.2f}{std}", _delta_text(first), _delta_text(prev)]
        memory = list(result.memory.values())
        cells.append(f"{sum(memory) / len(memory) / 2**30:.2f}" if memory else "—")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + [""] + _legend(plan, results))


def _legend(plan: Plan, results: list[RowResult]) -> list[str]:
    settings = plan.settings
    kinds = {r.memory_kind for r in results if r.memory_kind}
    steps = sorted({s for r in results for s in r.steps.values()})
    lines = [
        f"mIoU (%) on the validation scans of {settings.data}, mean ± sample std over seeds 0..{settings.seeds - 1} "
        f"(n: seeds finished); rows that vote are scored with temporal voting, the others without.",
        f"Δ: difference of the means to the first / the previous row with results; * : beyond the seed spread, "
        f"{TEST_DESCRIPTION}.",
    ]
    if steps:
        lines.append(f"pretraining steps per cell: {', '.join(map(str, steps))}; peak memory of the pretraining: "
                     f"{', '.join(sorted(kinds)) or '—'} (process_max_rss includes the interpreter and torch).")
    for position, result in enumerate(results):
        row = result.planned.row
        if result.planned.skip:
            lines.append(f"row {position + 1} ({row.name}) not run: {result.planned.skip}")
        elif result.planned.owner != row.name:
            lines.append(f"row {position + 1} ({row.name}) trains what row {result.planned.owner} trains and reads "
                         f"its cells{' with temporal voting' if row.voting else ''}.")
        lines.extend(f"row {position + 1} ({row.name}): {note}" for note in result.notes)
    teachers = sorted({t for r in results for t in r.teachers if t != "random init"})
    if DEMO_TEACHER in teachers:
        lines.append(f"teacher: {DEMO_TEACHER}, the random-init DEMO teacher (no image weights here): the table "
                     "measures what the losses learn from the superpixels and point clouds, not a paper result.")
    elif teachers:
        lines.append(f"teacher: {', '.join(teachers)}")
    return lines


def table_document(plan: Plan, results: list[RowResult]) -> dict[str, Any]:
    """``ablation.json``: every row's per-seed values, spreads and comparisons."""
    rows = []
    comparisons = {mode: _comparisons(results, mode) for mode in plan.settings.probes}
    for position, result in enumerate(results):
        probes = {}
        for mode in plan.settings.probes:
            spread = result.spread(mode)
            first, prev = comparisons[mode][position]
            probes[mode] = {
                "miou_by_seed": {str(s): v for s, v in sorted(result.scores.get(mode, {}).items())},
                "n": spread.n if spread else 0, "mean": spread.mean if spread else None,
                "std": spread.std if spread else None,
                "delta_first": first.__dict__ if first else None, "delta_prev": prev.__dict__ if prev else None,
            }
        rows.append({"name": result.planned.row.name, "label": result.planned.row.title, "skip": result.planned.skip,
                     "cells_of": result.planned.owner or None, "voting": result.planned.row.voting, "probes": probes,
                     "peak_memory_bytes_by_seed": {str(s): v for s, v in sorted(result.memory.items())},
                     "memory_kind": result.memory_kind or None, "notes": result.notes})
    return {"format": TABLE_FORMAT, "format_version": TABLE_VERSION, "grid": plan.settings.grid.name,
            "data": str(plan.settings.data), "seeds": plan.settings.seeds, "fraction": plan.settings.fraction,
            "test": TEST_DESCRIPTION, "rows": rows}


def write_table(plan: Plan, results: list[RowResult]) -> tuple[str, Path, Path]:
    """Write ``ablation.md`` and ``ablation.json`` under OUT; returns (text, md path, json path)."""
    out = plan.settings.out
    out.mkdir(parents=True, exist_ok=True)
    text = format_table(plan, results)
    markdown = out / "ablation.md"
    with atomic_path(markdown) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    document = atomic_write_json(table_document(plan, results), out / "ablation.json")
    return text, markdown, document
