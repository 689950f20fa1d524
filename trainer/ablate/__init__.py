"""`superflow-train ablate`: the paper's ablation tables as one command (docs/ABLATE.md).

A grid (`grid.Grid`: rows of config overrides; the named ones in `grids.py`) runs over N seeds; each
(row, seed, probe) is its own resumable run folder (`plan.py`, `cell.py`), units run side by side in
worker processes (`runner.py`), and the table gives mean ± std per cell, the difference to the first
and previous rows and whether it exceeds the seed spread (`stats.py`, `table.py`), with a PNG
(`plot.py`).
"""
