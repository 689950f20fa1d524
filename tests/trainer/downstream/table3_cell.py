"""Read one cell of the Table 3 that `superflow-train report` writes, for the dataset tests that run the
whole path (synthetic writer -> pipeline -> finetune -> evaluate -> report)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from click.testing import CliRunner

from superflow.trainer.cli import main

TABLE3_HEADING = "Domain generalisation"


def report_cell(run: Path, out: Path, column: str, row: str = "Random init") -> str:
    """`report --runs RUN --out OUT`, then the text of ``row``'s cell under ``column`` in Table 3."""
    result = CliRunner().invoke(main, ["report", "--runs", str(run), "--out", str(out)])
    assert result.exit_code == 0, result.output
    text = (out / "results.md").read_text(encoding="utf-8")
    assert TABLE3_HEADING in text, text
    table = text[text.index(TABLE3_HEADING):]
    lines = [line for line in table.splitlines() if line.startswith("|")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    assert column in header, (column, header)
    (cells,) = [[c.strip() for c in line.strip("|").split("|")] for line in lines if line.startswith(f"| {row} ")]
    return cells[header.index(column)]


def assert_cell_is_the_evaluation(cell: str, run: Path, *, voted: bool) -> None:
    """The cell shows the run's eval.json mIoU (%), and its voted one, or ``n/a`` where it could not vote."""
    doc = json.loads((run / "eval.json").read_text(encoding="utf-8"))
    match = re.fullmatch(r"(\d+\.\d\d) / (\d+\.\d\d|n/a)", cell)
    assert match, cell
    assert match.group(1) == f"{100 * doc['without_voting']['miou']:.2f}"
    if voted:
        assert match.group(2) == f"{100 * doc['with_voting']['miou']:.2f}"
    else:
        assert match.group(2) == "n/a" and doc.get("voting_unavailable"), doc
