"""Where an evaluated run goes in the paper's tables: Table 2 (nuScenes, SemanticKITTI, Waymo) and
Table 3 (domain generalisation on seven datasets), and the tables' markdown text.

A run is one cell: its row (random init or a pretrained backbone), its dataset (frames.parquet's name,
e.g. ``semantickitti`` or ``nuscenes/v1.0-mini``; the part before any "/" picks the column group) and
its portion (``LP``, ``1%``, ``5%``, ``10%``, ``25%``, ``Half``, ``Full``); the cell is mIoU without /
with temporal voting (`trainer.eval.report.paper_table`).

* Table 2: nuScenes (LP, 1%, 5%, 10%, 25%, Full), KITTI (1%), Waymo (1%), printed for the groups a run
  fills. A dataset of neither table gets a group of its own here, with nuScenes' columns. When a report
  holds one group of nuScenes' columns only (nuScenes, or one other dataset), the header names the
  portions alone (``| Method | LP | 1% | ...``), as the table has always printed; otherwise each
  column is "<dataset> <portion>".
* Table 3: ScriKITTI (1%, 10%), Rellis-3D (1%, 10%), SemPOSS (Half, Full), SemSTF (Half, Full),
  SynLiDAR (1%, 10%), DAPS-3D (Half, Full), Synth4D (1%, 10%): all seven groups, always, in the
  paper's order (a cell no run fills prints "—"), under the caption `TABLE3_CAPTION`.

A run at a portion its group does not list (ScribbleKITTI at Half, say) adds that column to its group, in
the order LP, 1%, 5%, 10%, 25%, Half, Full. A run scored where voting cannot work (no poses) shows
"n/a" after the slash (`trainer.eval.report.NO_VOTE`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from superflow.schemas.errors import ConfigError
from superflow.trainer.eval.report import TV_SUFFIX, paper_table

PORTION_ORDER: tuple[str, ...] = ("LP", "1%", "5%", "10%", "25%", "Half", "Full")
TABLE2_PORTIONS: tuple[str, ...] = ("LP", "1%", "5%", "10%", "25%", "Full")
TABLE3_CAPTION = "Domain generalisation (the paper's Table 3 shape: fine-tuned on seven datasets):"


@dataclass(frozen=True)
class TableDataset:
    """A column group: its head in the paper, the dataset names that fill it (before any "/"), its portions."""

    title: str
    names: tuple[str, ...]
    portions: tuple[str, ...]


# The names are the adapters' `dataset.name`s, and the spellings Seal's data folders use (DATASETS.md section 1).
TABLE2: tuple[TableDataset, ...] = (
    TableDataset("nuScenes", ("nuscenes",), TABLE2_PORTIONS),
    TableDataset("KITTI", ("semantickitti",), ("1%",)),
    TableDataset("Waymo", ("waymo", "waymo_open"), ("1%",)),
)
TABLE3: tuple[TableDataset, ...] = (
    TableDataset("ScriKITTI", ("scribblekitti",), ("1%", "10%")),
    TableDataset("Rellis-3D", ("rellis3d", "rellis-3d", "rellis_3d"), ("1%", "10%")),
    TableDataset("SemPOSS", ("semanticposs",), ("Half", "Full")),
    TableDataset("SemSTF", ("semanticstf",), ("Half", "Full")),
    TableDataset("SynLiDAR", ("synlidar",), ("1%", "10%")),
    TableDataset("DAPS-3D", ("daps3d", "daps-3d", "daps"), ("Half", "Full")),
    TableDataset("Synth4D", ("synth4d", "syn4d"), ("1%", "10%")),
)


@dataclass(frozen=True)
class Cell:
    """One evaluated run's place and scores (mIoU %, voted None = not run, or `NO_VOTE`)."""

    row: str
    dataset: str
    portion: str
    plain: float | None
    voted: float | str | None
    source: str


def dataset_group(dataset: str) -> tuple[int, TableDataset]:
    """(2 or 3, the group) of a dataset name; a dataset of neither table is a Table 2 group of its own."""
    family = dataset.split("/")[0].lower()
    for number, table in ((2, TABLE2), (3, TABLE3)):
        for group in table:
            if family in group.names:
                return number, group
    return 2, TableDataset(family or "(dataset not recorded)", (family,), TABLE2_PORTIONS)


def _columns(group: TableDataset, cells: Sequence[Cell]) -> list[str]:
    wanted = set(group.portions) | {c.portion for c in cells}
    unknown = sorted(wanted - set(PORTION_ORDER))
    if unknown:
        raise ConfigError(f"portions {unknown} of {group.title} are not table columns; known: {list(PORTION_ORDER)}")
    return [p for p in PORTION_ORDER if p in wanted]


def _rows(cells: Sequence[Cell], random_row: str) -> dict[str, dict[str, float | str | None]]:
    rows: dict[str, dict[str, float | str | None]] = {}
    if any(c.row == random_row for c in cells):
        rows[random_row] = {}  # first, as in the paper
    for cell in cells:
        rows.setdefault(cell.row, {})
    return rows


def render_table(groups: Sequence[TableDataset], cells: Sequence[Cell], *, random_row: str, prefixed: bool) -> str:
    """One table of ``groups``' columns (``"<title> <portion>"`` when ``prefixed``), one row per model."""
    rows = _rows(cells, random_row)
    columns: list[str] = []
    for group in groups:
        mine = [c for c in cells if dataset_group(c.dataset)[1] == group]
        for portion in _columns(group, mine):
            header = f"{group.title} {portion}" if prefixed else portion
            columns.append(header)
            for cell in (c for c in mine if c.portion == portion):
                scores = rows[cell.row]
                if header in scores:
                    raise ConfigError(f"two runs fill row {cell.row!r}, column {header!r} (the second: {cell.source}); "
                                      "pass one")
                scores[header], scores[f"{header}{TV_SUFFIX}"] = cell.plain, cell.voted
    return paper_table(rows, columns)


def render_tables(cells: Sequence[Cell], *, random_row: str) -> str:
    """The Table 2 text (groups with runs) and, when a run fills one, the Table 3 text (every group)."""
    if not cells:
        raise ConfigError("no evaluated run to put in a table")
    by_table: dict[int, list[Cell]] = {2: [], 3: []}
    groups2: list[TableDataset] = []
    for cell in cells:
        number, group = dataset_group(cell.dataset)
        by_table[number].append(cell)
        if number == 2 and group not in groups2:
            groups2.append(group)
    ordered2 = [g for g in TABLE2 if g in groups2] + [g for g in groups2 if g not in TABLE2]
    parts = []
    if by_table[2]:
        plain_header = len(ordered2) == 1 and ordered2[0].portions == TABLE2_PORTIONS
        parts.append(render_table(ordered2, by_table[2], random_row=random_row, prefixed=not plain_header))
    if by_table[3]:
        parts.append(TABLE3_CAPTION + "\n\n" + render_table(TABLE3, by_table[3], random_row=random_row, prefixed=True))
    return "\n".join(parts)
