"""From a grid to the work: each row's resolved configs, the rows that cannot run on the given shards,
and the units and cells with the requests stored in their folders.

* A **cell** is (row, seed, probe): one downstream run folder ``OUT/<row>/seed-<s>/<probe>/`` (``lp``
  or ``finetune-<fraction>``) that ends with ``model.pt``, ``eval.json`` and ``result.json``.
* A **unit** is (row, seed): the pretraining ``OUT/<row>/seed-<s>/pretrain/`` and the cells that probe
  it, one after the other. Units are what ``--jobs`` runs side by side and ``--cell I/N`` hands out,
  so no two jobs ever write one folder.
* Rows whose training is identical (same pretraining shards, same resolved pretraining and probe
  configs) share their units; the first of them names the folders. The components grid's +TV row
  reads the +CTL row's cells, scored with voting.

Every folder stores its **request** (``request.json``: the resolved configs without the keys that only
observe a run, the seed, and a digest of the shards' ``frames.parquet`` and ``config.yaml``; folder
paths are not part of it, so cells made on another machine are recognised). A folder whose request
differs from the plan's is never overwritten (`AblationError`).
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from superflow.schemas.config import config_to_dict, resolve_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.ablate.grid import Grid, Row
from superflow.trainer.ablate.grids import Preset
from superflow.trainer.downstream.config import DownstreamConfig
from superflow.trainer.settings import RESUMABLE_KEYS, PretrainConfig

logger = logging.getLogger(__name__)

REQUEST_FORMAT = "superflow.ablate.request"
REQUEST_VERSION = 1
PROBE_NAMES = {"lp": ("linear_probe",), "finetune": ("finetune",), "both": ("linear_probe", "finetune")}
# Keys that only observe a run or say where it runs: not part of a request. For pretraining, the keys a
# resume may change, except run.max_steps (where a run stops changes what it computes).
OBSERVED_PRETRAIN_KEYS = RESUMABLE_KEYS - {"run.max_steps"}
OBSERVED_PROBE_KEYS = frozenset({"run.device", "run.progress", "run.log_every"})
SPLIT_FILE = "label_splits.json"


@dataclass(frozen=True)
class AblationSettings:
    """What `superflow-train ablate` runs (CLI options, one to one).

    Attributes:
        grid: the rows.
        data: the shards every row pretrains on unless it has its own, and that every probe trains
            and evaluates on (the downstream protocol stays fixed; only pretraining varies).
        out: the ablation folder.
        seeds: seeds 0 .. seeds - 1 (pretraining ``run.seed`` and the probes' ``run.seed``; the label
            split ``data.split_seed`` stays fixed, so every cell fine-tunes on the same scans).
        probes: ``linear_probe`` and/or ``finetune``.
        fraction: the fine-tuning label fraction (linear probing uses every training scan).
        preset: base overrides (`grids.preset`).
        pretrain_yaml, probe_yaml: YAML files over the defaults (``--config``, ``--probe-config``).
        pretrain_set, probe_set: ``key=value`` overrides after the preset and the grid's base, before
            the row's own.
        device: ``run.device`` of every run.
        threads: torch threads per job.
    """

    grid: Grid
    data: Path
    out: Path
    seeds: int = 3
    probes: tuple[str, ...] = ("linear_probe",)
    fraction: float = 0.01
    preset: Preset = field(default_factory=Preset)
    pretrain_yaml: Path | None = None
    probe_yaml: Path | None = None
    pretrain_set: tuple[str, ...] = ()
    probe_set: tuple[str, ...] = ()
    device: str = "auto"
    threads: int = 1

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ConfigError(f"--seeds must be >= 1, got {self.seeds}")
        if not self.probes or any(p not in ("linear_probe", "finetune") for p in self.probes):
            raise ConfigError(f"probes must be linear_probe and/or finetune, got {list(self.probes)}")
        if not 0.0 < self.fraction <= 1.0:
            raise ConfigError(f"--fraction must lie in (0, 1] (1% is 0.01), got {self.fraction}")
        if self.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {self.threads}")


@dataclass(frozen=True)
class CellSpec:
    """One probe of a unit: its run folder, config and the request stored there."""

    mode: str
    folder: Path
    config: DownstreamConfig
    data: Path
    split_file: Path
    request: dict[str, Any]


@dataclass(frozen=True)
class UnitSpec:
    """One pretraining (or a random init) and the cells that probe it; picklable, for a worker process."""

    key: str
    folder: Path
    seed: int
    init: str
    data: Path | None
    config: PretrainConfig | None
    request: dict[str, Any]
    cells: tuple[CellSpec, ...]
    threads: int = 1


@dataclass(frozen=True)
class PlannedRow:
    """A row, why it cannot run here (None: it runs), and the units (one per seed) it reads."""

    row: Row
    skip: str | None
    units: tuple[str, ...] = ()
    owner: str = ""


@dataclass(frozen=True)
class Plan:
    """The rows in grid order and every unit by key (shared units appear once)."""

    settings: AblationSettings
    rows: tuple[PlannedRow, ...]
    units: dict[str, UnitSpec]

    def cell(self, planned: PlannedRow, seed: int, mode: str) -> CellSpec:
        """The cell of ``planned`` for ``seed`` and probe ``mode``."""
        unit = self.units[planned.units[seed]]
        return next(c for c in unit.cells if c.mode == mode)


def probe_folder(mode: str, fraction: float) -> str:
    """``lp``, or ``finetune-<fraction>`` (e.g. ``finetune-0.01``)."""
    return "lp" if mode == "linear_probe" else f"finetune-{fraction:g}"


def make_plan(settings: AblationSettings) -> Plan:
    """Resolve every row (configs are checked here, before anything runs) into units and cells."""
    digests: dict[Path, str] = {}
    units: dict[str, UnitSpec] = {}
    owners: dict[str, str] = {}
    rows = []
    for row in settings.grid.rows:
        data = (row.data or settings.data).resolve()
        configs = [_resolve(settings, row, seed) for seed in range(settings.seeds)]
        skip = _skip_reason(row, data, configs[0][0], explicit=row.data is not None)
        if skip is not None:
            logger.warning("ablation row %s is not run: %s", row.name, skip)
            rows.append(PlannedRow(row, skip))
            continue
        specs = [_unit(settings, row, seed, data, pretrain, probes, digests)
                 for seed, (pretrain, probes) in enumerate(configs)]
        identity = json.dumps([_without_seed(specs[0])], sort_keys=True)
        owner = owners.setdefault(identity, row.name)
        if owner != row.name:
            logger.info("ablation row %s trains what row %s trains: it reads that row's cells", row.name, owner)
        keys = tuple(f"{owner}/seed-{seed}" for seed in range(settings.seeds))
        for key, spec in zip(keys, specs):
            units.setdefault(key, spec)
        rows.append(PlannedRow(row, None, keys, owner))
    return Plan(settings, tuple(rows), units)


def _resolve(settings: AblationSettings, row: Row, seed: int) -> tuple[PretrainConfig | None, dict[str, DownstreamConfig]]:
    run = (f"run.seed={seed}", "run.progress=false", f"run.device={settings.device}")
    pretrain = None
    if row.init == "pretrained":
        overrides = (*settings.preset.pretrain, *settings.grid.pretrain, *settings.pretrain_set, *row.pretrain, *run)
        pretrain = _checked(PretrainConfig, settings.pretrain_yaml, overrides, row, "pretraining")
    probes = {}
    for mode in settings.probes:
        base = settings.preset.linear_probe if mode == "linear_probe" else settings.preset.finetune
        fraction = 1.0 if mode == "linear_probe" else settings.fraction
        overrides = (*base, *settings.grid.probe, *settings.probe_set, *row.probe, f"data.fraction={fraction}", *run)
        probes[mode] = _checked(DownstreamConfig, settings.probe_yaml, overrides, row, mode.replace("_", " "))
    return pretrain, probes


def _checked(cls: type, yaml_path: Path | None, overrides: tuple[str, ...], row: Row, what: str) -> Any:
    try:
        return resolve_config(cls, yaml_path, overrides)
    except ConfigError as exc:
        raise ConfigError(f"ablation row {row.name}, {what} config: {exc}") from exc


def _unit(settings: AblationSettings, row: Row, seed: int, data: Path, pretrain: PretrainConfig | None,
          probes: dict[str, DownstreamConfig], digests: dict[Path, str]) -> UnitSpec:
    folder_name = f"{row.name}/seed-{seed}"
    folder = settings.out / row.name / f"seed-{seed}"
    probe_data = settings.data.resolve()
    request = {
        "format": REQUEST_FORMAT, "format_version": REQUEST_VERSION, "seed": seed, "init": row.init,
        "data": _digest(data, digests) if pretrain is not None else None,
        "pretrain": _flat_request(config_to_dict(pretrain), OBSERVED_PRETRAIN_KEYS) if pretrain is not None else None,
    }
    cells = tuple(
        CellSpec(mode, folder / probe_folder(mode, settings.fraction), config, probe_data,
                 settings.out / SPLIT_FILE,
                 {"unit": request, "mode": mode, "data": _digest(probe_data, digests),
                  "probe": _flat_request(config_to_dict(config), OBSERVED_PROBE_KEYS)})
        for mode, config in probes.items()
    )
    return UnitSpec(folder_name, folder, seed, row.init, data if pretrain is not None else None, pretrain, request,
                    cells, settings.threads)


def _without_seed(unit: UnitSpec) -> dict[str, Any]:
    """What makes two rows' training identical: the unit's and its cells' requests at seed 0."""
    return {"unit": unit.request, "cells": [c.request for c in unit.cells]}


def _flat_request(tree: dict[str, Any], ignore: frozenset[str], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat_request(value, ignore, f"{name}."))
        elif name not in ignore:
            out[name] = value
    return out


def _digest(data: Path, cache: dict[Path, str]) -> str:
    """SHA-256 of the folder's frames.parquet and pipeline settings (config.yaml without
    ``dataset.dataroot``, if there is one): the shards' identity, not where they or their dataset lie."""
    if data not in cache:
        frames = data / "frames.parquet"
        if not frames.is_file():
            raise ConfigError(f"{data}: no frames.parquet; --data / --row-data must name a pipeline output folder")
        digest = hashlib.sha256(frames.read_bytes())
        settings = _pipeline_settings(data)
        if settings is not None:
            if isinstance(settings.get("dataset"), dict):
                settings["dataset"].pop("dataroot", None)
            digest.update(json.dumps(settings, sort_keys=True).encode())
        cache[data] = digest.hexdigest()
    return cache[data]


def _pipeline_settings(data: Path) -> dict[str, Any] | None:
    """The pipeline config the shards were made with (``DATA/config.yaml``), or None without one."""
    path = data / "config.yaml"
    if not path.is_file():
        return None
    settings = yaml.safe_load(path.read_text(encoding="utf-8"))
    return settings if isinstance(settings, dict) else {}


def _skip_reason(row: Row, data: Path, pretrain: PretrainConfig | None, *, explicit: bool) -> str | None:
    """Why ``row`` cannot pretrain on ``data`` (None when it can)."""
    if pretrain is None:
        return None
    if row.needs and not explicit:
        return f"needs {row.needs}: pass --row-data {row.name}=DIR"
    problem = check_requirements(row.requires, data)
    if problem is not None and not (explicit and problem.startswith("cannot check")):
        return f"{problem}; make such shards and pass --row-data {row.name}=DIR"
    if problem is not None:
        logger.warning("ablation row %s: %s; trusting --row-data", row.name, problem)
    return _sweeps_problem(pretrain, data)


def check_requirements(requires: tuple[str, ...], data: Path) -> str | None:
    """The first pipeline setting in ``requires`` that ``data/config.yaml`` contradicts, as a sentence."""
    if not requires:
        return None
    settings = _pipeline_settings(data)
    if settings is None:
        return f"cannot check that {data} was made with {', '.join(requires)} (no config.yaml)"
    for item in requires:
        key, _, text = item.partition("=")
        actual: Any = settings
        for part in key.split("."):
            actual = actual.get(part) if isinstance(actual, dict) else None
        if not _same(yaml.safe_load(text), actual):
            return f"needs shards made with {item} ({data} has {key}={json.dumps(actual)})"
    return None


def _same(expected: Any, actual: Any) -> bool:
    numbers = (int, float)
    if isinstance(expected, numbers) and isinstance(actual, numbers) and not isinstance(expected, bool):
        return abs(float(expected) - float(actual)) <= 1e-9 * max(1.0, abs(float(expected)))
    return bool(expected == actual)


def _sweeps_problem(config: PretrainConfig, data: Path) -> str | None:
    wanted = config.data.max_dense_sweeps
    if not config.data.dense or wanted is None:
        return None
    from superflow.trainer.data.summary import describe_data  # opens a shard

    stored = describe_data(data).num_sweeps
    if wanted > stored:
        return (f"needs {wanted} previous sweeps but {data} stores {stored}: make shards with "
                f"sweeps.num_sweeps={wanted} (or more) and pass them with --row-data")
    return None


def select_units(plan: Plan, *, cell: tuple[int, int] | None = None, only: tuple[str, ...] = ()) -> list[UnitSpec]:
    """The units to run: those of the rows in ``only`` (all when empty), then every N-th from I (``--cell I/N``).

    Raises:
        ConfigError: an unknown row in ``only``.
    """
    for name in only:
        plan.settings.grid.row(name)
    keys = [key for planned in plan.rows if not only or planned.row.name in only for key in planned.units]
    keys = list(dict.fromkeys(keys))
    if cell is not None:
        index, count = cell
        keys = keys[index::count]
    return [plan.units[key] for key in keys]


def parse_cell(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N.

    Raises:
        ConfigError: anything else.
    """
    head, _, tail = text.partition("/")
    try:
        index, count = int(head), int(tail)
    except ValueError:
        raise ConfigError(f"--cell takes I/N (job I of N, 0 <= I < N), got {text!r}") from None
    if count < 1 or not 0 <= index < count:
        raise ConfigError(f"--cell {text}: need 0 <= I < N (jobs are numbered from 0)")
    return index, count


def parse_row_data(items: tuple[str, ...]) -> dict[str, Path]:
    """``("ROW=DIR", ...)`` -> {row: Path}.

    Raises:
        ConfigError: an item without ``=`` or a row named twice.
    """
    out: dict[str, Path] = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise ConfigError(f"--row-data takes ROW=DIR, got {item!r}")
        if name in out:
            raise ConfigError(f"--row-data names row {name} twice")
        out[name] = Path(folder)
    return out
