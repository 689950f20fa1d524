"""An ablation grid: rows of config overrides on top of a base config, and the YAML file that holds one.

A row names a variant of the pretraining (``key=value`` overrides of `superflow-train pretrain`'s
config), optionally other downstream settings, its own pretraining shards and how it is scored. The
grid file (``--grid FILE.yaml``)::

    name: my-grid                        # optional (default: the file's stem)
    base:                                # optional: overrides shared by every row
      pretrain: [optim.epochs=2]
      probe: [optim.epochs=50]           # both probes (linear probing and fine-tuning)
    rows:
      - name: baseline                   # folder-safe: letters, digits, '.', '_', '-'
        label: "spatial only"            # optional: the table's text (default: name)
        overrides: [loss.d2s=false, data.dense=false]    # pretraining overrides (alias: pretrain)
        probe: []                        # optional: downstream overrides of this row
        data: ../shards-novc             # optional: this row's pretraining shards (relative: to the file)
        requires: [unify.view_consistency=false]   # optional: pipeline settings its shards must have
        voting: false                    # optional: score with temporal voting (an evaluation setting)
        init: pretrained                 # optional: `random` probes a random-init backbone (no pretraining)

Unknown keys are errors. Config keys themselves are checked when the rows are resolved (`plan.py`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from superflow.schemas.errors import ConfigError

INITS = ("pretrained", "random")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_ROW_KEYS = {"name", "label", "overrides", "pretrain", "probe", "data", "requires", "needs", "voting", "init"}
_GRID_KEYS = {"name", "description", "base", "rows"}


@dataclass(frozen=True)
class Row:
    """One row of an ablation table.

    Attributes:
        name: folder-safe identifier (the row's run folders are named after it).
        label: what the table shows.
        pretrain: ``key=value`` overrides of the pretraining config, on top of the grid's base.
        probe: ``key=value`` overrides of the downstream config (both probes), on top of the base.
        data: this row's pretraining shards; None = the command's ``--data``.
        requires: pipeline ``key=value`` settings the row's pretraining shards must have been made
            with, checked against ``DATA/config.yaml`` (`plan.check_requirements`).
        needs: when set, the row cannot run on ``--data`` at all and says here what it needs (e.g.
            shards made with another teacher); it runs only when given its own data.
        voting: the row's score is the one with temporal voting (Algorithm 1), else without.
        init: ``"pretrained"`` or ``"random"`` (a random-init backbone is probed; nothing pretrains).
    """

    name: str
    label: str = ""
    pretrain: tuple[str, ...] = ()
    probe: tuple[str, ...] = ()
    data: Path | None = None
    requires: tuple[str, ...] = ()
    needs: str = ""
    voting: bool = False
    init: str = "pretrained"

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ConfigError(f"ablation row name {self.name!r} must be folder-safe: letters, digits, '.', '_', '-' "
                              "(use `label` for the table's text)")
        if self.init not in INITS:
            raise ConfigError(f"row {self.name}: init must be one of {list(INITS)}, got {self.init!r}")
        for item in (*self.pretrain, *self.probe, *self.requires):
            if "=" not in item:
                raise ConfigError(f"row {self.name}: {item!r} is not a key=value override")
        if self.init == "random" and self.pretrain:
            raise ConfigError(f"row {self.name}: init=random pretrains nothing, so its pretraining overrides "
                              f"{list(self.pretrain)} would be ignored; remove them")

    @property
    def title(self) -> str:
        """The label, or the name when there is none."""
        return self.label or self.name


@dataclass(frozen=True)
class Grid:
    """Rows (the first is the reference every difference is taken to) and the overrides they share."""

    name: str
    rows: tuple[Row, ...]
    pretrain: tuple[str, ...] = ()
    probe: tuple[str, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not self.rows:
            raise ConfigError(f"ablation grid {self.name!r} has no rows")
        names = [row.name for row in self.rows]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ConfigError(f"ablation grid {self.name!r} names rows {twice} more than once")

    def row(self, name: str) -> Row:
        """The row called ``name``.

        Raises:
            ConfigError: naming the rows there are.
        """
        for row in self.rows:
            if row.name == name:
                return row
        raise ConfigError(f"grid {self.name!r} has no row {name!r}; rows: {[r.name for r in self.rows]}")

    def with_data(self, data: dict[str, Path]) -> Grid:
        """This grid with the rows named in ``data`` pretraining on those folders (``--row-data``)."""
        for name in data:
            self.row(name)  # unknown names are errors
        rows = tuple(_replace_data(row, data[row.name]) if row.name in data else row for row in self.rows)
        return Grid(self.name, rows, self.pretrain, self.probe, self.description)


def _replace_data(row: Row, data: Path) -> Row:
    return Row(row.name, row.label, row.pretrain, row.probe, data, row.requires, row.needs, row.voting, row.init)


def load_grid(path: str | Path) -> Grid:
    """Read a grid YAML file (layout: the module docstring).

    Raises:
        ConfigError: a malformed file, naming it and the bad entry.
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the ablation grid ({exc})") from exc
    if not isinstance(document, dict):
        raise ConfigError(f"{path}: an ablation grid is a mapping with `rows:` (see superflow.trainer.ablate.grid)")
    _check_keys(document, _GRID_KEYS, str(path))
    base = document.get("base") or {}
    if not isinstance(base, dict):
        raise ConfigError(f"{path}: `base` must be a mapping with `pretrain:` and/or `probe:` lists")
    _check_keys(base, {"pretrain", "probe"}, f"{path}: base")
    rows = document.get("rows")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"{path}: `rows` must be a non-empty list of rows, each with a `name`")
    return Grid(
        name=str(document.get("name") or path.stem),
        rows=tuple(_row(entry, path, i) for i, entry in enumerate(rows)),
        pretrain=_strings(base.get("pretrain"), f"{path}: base.pretrain"),
        probe=_strings(base.get("probe"), f"{path}: base.probe"),
        description=str(document.get("description") or ""),
    )


def _row(entry: Any, path: Path, position: int) -> Row:
    where = f"{path}: rows[{position}]"
    if not isinstance(entry, dict) or "name" not in entry:
        raise ConfigError(f"{where} must be a mapping with a `name`")
    _check_keys(entry, _ROW_KEYS, where)
    if "overrides" in entry and "pretrain" in entry:
        raise ConfigError(f"{where}: give `overrides` or `pretrain` (the same list), not both")
    data = entry.get("data")
    return Row(
        name=str(entry["name"]),
        label=str(entry.get("label") or ""),
        pretrain=_strings(entry.get("overrides", entry.get("pretrain")), f"{where}.overrides"),
        probe=_strings(entry.get("probe"), f"{where}.probe"),
        data=(path.parent / str(data)).resolve() if data else None,
        requires=_strings(entry.get("requires"), f"{where}.requires"),
        needs=str(entry.get("needs") or ""),
        voting=_bool(entry.get("voting", False), f"{where}.voting"),
        init=str(entry.get("init") or "pretrained"),
    )


def _check_keys(mapping: dict[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(map(str, mapping)) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; known: {sorted(known)}")


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, (str, int, float, bool)) for v in value):
        raise ConfigError(f"{where} must be a list of key=value strings, got {value!r}")
    return tuple(str(v) for v in value)


def _bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where} must be true or false, got {value!r}")
    return value

