"""`superflow-train ablate`: the paper's ablation tables as one command (docs/ABLATE.md).

A grid (`grid.Grid`: rows of config overrides; the named ones in `grids.py`) runs over N seeds; each
(row, seed, probe) is its own resumable run folder (`plan.py`, `cell.py`), units run side by side in
worker processes (`runner.py`), and the table gives mean ± std per cell, the difference to the first
and previous rows and whether it exceeds the seed spread (`stats.py`, `table.py`), with a PNG
(`plot.py`).
"""

from superflow.trainer.ablate.ablation import AblationReport, run_ablation
from superflow.trainer.ablate.grid import Grid, Row, load_grid
from superflow.trainer.ablate.grids import GRIDS, Preset, named_grid, preset
from superflow.trainer.ablate.plan import AblationSettings, make_plan, parse_cell, parse_row_data, select_units

__all__ = [
    "GRIDS",
    "AblationReport",
    "AblationSettings",
    "Grid",
    "Preset",
    "Row",
    "load_grid",
    "make_plan",
    "named_grid",
    "parse_cell",
    "parse_row_data",
    "preset",
    "run_ablation",
    "select_units",
]
