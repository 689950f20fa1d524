"""The only module of the engine that touches the output folder.

Layout under the output root:

    stages/<stage>/<unit>.npz    the unit's output values (see `codec.py`), absent if nothing to store
    stages/<stage>/<unit>.json   the sidecar: fingerprint, per-sample status and reason, timings

An intermediate output is deleted once every stage reading it is done (`release.py`): the data file is
rewritten without it, or deleted with the last; the sidecar stays, naming it `released`, so the unit is
still known to be up to date.

Both are written atomically (`superflow.schemas.atomic`: hidden temporary sibling, then rename), the data file first. A sidecar
therefore only ever describes a complete data file, and "sidecar present with the expected fingerprint"
is what "this (stage, unit) is done" means: a run killed at any moment leaves finished units intact
and at most some hidden temporaries, which the next run deletes.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from superflow.pipeline.dag.codec import read_tree, write_tree
from superflow.pipeline.dag.stage import STATUS_OK, STATUS_QUARANTINED, STATUS_SKIPPED
from superflow.pipeline.base.errors import DataFileError, StageError
from superflow.schemas.atomic import atomic_write, stale_temporaries

logger = logging.getLogger(__name__)

SIDECAR_FORMAT = "superflow.stage-sidecar"
SIDECAR_VERSION = 1
_STATUSES = frozenset({STATUS_OK, STATUS_QUARANTINED, STATUS_SKIPPED})


@dataclass(frozen=True)
class SampleState:
    """One sample's fate in one stage. `reason` is None exactly when `status` is "ok"."""

    status: str
    reason: str | None = None


@dataclass(frozen=True)
class Sidecar:
    """What is known about one (stage, unit) output without opening it."""

    stage: str
    unit: str
    version: int
    fingerprint: str
    samples: Mapping[str, SampleState]  # every sample of the unit, in time order
    has_data: bool
    inputs: Mapping[str, str] = field(default_factory=dict)  # input name -> its fingerprint
    # What the stage's sinks wrote (output name -> the sink's record; None: never recorded, an older sidecar)
    sinks: Mapping[str, Any] | None = field(default_factory=dict)
    data_bytes: int | None = None  # the size of the data file it describes (None: not recorded)
    # Outputs deleted on purpose once every stage reading them had consumed them (the graph's
    # intermediates, `release.py`): still up to date, but read again only after a recompute. The data
    # file then holds the other outputs (`data_bytes` its new size), or is gone (`has_data` false).
    released: tuple[str, ...] = ()
    config: Any = None  # the canonical config slice, for people reading the file
    started_at: float = 0.0  # unix seconds
    finished_at: float = 0.0
    worker: str = ""

    @property
    def duration_s(self) -> float:
        return self.finished_at - self.started_at

    def to_json(self) -> str:
        return json.dumps(
            {
                "format": SIDECAR_FORMAT,
                "format_version": SIDECAR_VERSION,
                "stage": self.stage,
                "unit": self.unit,
                "version": self.version,
                "fingerprint": self.fingerprint,
                "has_data": self.has_data,
                "inputs": dict(self.inputs),
                "sinks": None if self.sinks is None else dict(self.sinks),
                "data_bytes": self.data_bytes,
                "released": list(self.released),
                "config": self.config,
                "started_at": self.started_at,
                "finished_at": self.finished_at,
                "duration_s": self.duration_s,
                "worker": self.worker,
                "samples": {t: {"status": s.status, "reason": s.reason} for t, s in self.samples.items()},
            },
            indent=1,
        )

    @classmethod
    def from_json(cls, text: str) -> Sidecar:
        """Parse a sidecar; StageError when it is not one or has another format version."""
        try:
            raw = json.loads(text)
            if raw.get("format") != SIDECAR_FORMAT or raw.get("format_version") != SIDECAR_VERSION:
                raise StageError(f"sidecar format {raw.get('format')!r} v{raw.get('format_version')!r}, expected {SIDECAR_FORMAT!r} v{SIDECAR_VERSION}")
            samples = {t: SampleState(status=s["status"], reason=s["reason"]) for t, s in raw["samples"].items()}
            if any(s.status not in _STATUSES for s in samples.values()):
                raise StageError(f"sidecar has a status outside {sorted(_STATUSES)}")
            return cls(
                stage=raw["stage"],
                unit=raw["unit"],
                version=int(raw["version"]),
                fingerprint=raw["fingerprint"],
                samples=samples,
                has_data=bool(raw["has_data"]),
                inputs=dict(raw["inputs"]),
                sinks=dict(raw["sinks"]) if raw.get("sinks") is not None else None,
                data_bytes=int(raw["data_bytes"]) if raw.get("data_bytes") is not None else None,
                released=tuple(str(n) for n in raw.get("released", ())),
                config=raw["config"],
                started_at=float(raw["started_at"]),
                finished_at=float(raw["finished_at"]),
                worker=str(raw["worker"]),
            )
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise StageError(f"malformed sidecar: {exc!r}") from exc


@dataclass(frozen=True)
class ArtifactStore:
    """Reads and writes stage outputs and sidecars under `root` (picklable, so workers get a copy).

    `types` are the dataclass types the outputs may hold (a graph's `stored_types`): only these are
    written and rebuilt (`codec.py`).
    """

    root: Path
    compress: bool = True  # Blosc-compress the arrays (`members.py`); False: raw, memory-mapped when read
    types: tuple[type, ...] = ()

    def stage_dir(self, stage: str) -> Path:
        return self.root / "stages" / stage

    def data_path(self, stage: str, unit: str) -> Path:
        return self.stage_dir(stage) / f"{unit}.npz"

    def sidecar_path(self, stage: str, unit: str) -> Path:
        return self.stage_dir(stage) / f"{unit}.json"

    def write_outputs(self, stage: str, unit: str, outputs: Mapping[str, Any]) -> Path:
        path = self.data_path(stage, unit)
        atomic_write(path, lambda handle: write_tree(handle, dict(outputs), compress=self.compress, types=self.types))
        return path

    def read_outputs(self, stage: str, unit: str, names: Collection[str] | None = None) -> dict[str, Any]:
        """The output values `stage` stored for `unit`, only `names` when given.

        Raises:
            DataFileError: the file is missing, damaged or not one this code writes, in one line naming
                the command that recomputes it (its sidecar says it is current, so a plain re-run would not).
        """
        path = self.data_path(stage, unit)
        fix = f"recompute it: run the same command with --stage {stage} --force (or delete {path})"
        try:
            tree = read_tree(path, names, types=self.types)
        except DataFileError as exc:
            raise DataFileError(f"{exc}; {fix}") from None
        if not isinstance(tree, dict):
            raise DataFileError(f"stage output {path} does not hold a dict of outputs; {fix}")
        return tree

    def write_sidecar(self, sidecar: Sidecar) -> Path:
        path = self.sidecar_path(sidecar.stage, sidecar.unit)
        text = sidecar.to_json().encode("utf-8")
        atomic_write(path, lambda handle: handle.write(text))
        return path

    def read_sidecar(self, stage: str, unit: str) -> Sidecar | None:
        """The sidecar of (stage, unit); None when there is none or it cannot be used (logged)."""
        path = self.sidecar_path(stage, unit)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        try:
            sidecar = Sidecar.from_json(text)
        except StageError as exc:
            logger.warning("ignoring sidecar %s (%s); the unit will be recomputed", path, exc)
            return None
        if (sidecar.stage, sidecar.unit) != (stage, unit):
            logger.warning("ignoring sidecar %s: it describes %s/%s", path, sidecar.stage, sidecar.unit)
            return None
        return sidecar

    def done(self, stage: str, unit: str, fingerprint: str) -> Sidecar | None:
        """The sidecar when (stage, unit) is up to date for `fingerprint`: its data file present too,
        of the size the sidecar recorded (a stat, no read). Outputs released on purpose (`Sidecar.released`)
        do not make it stale: the plan recomputes them only where a task that runs reads them."""
        sidecar = self.read_sidecar(stage, unit)
        if sidecar is None or sidecar.fingerprint != fingerprint:
            return None
        if sidecar.has_data:
            try:
                size = self.data_path(stage, unit).stat().st_size
            except OSError:
                logger.warning("%s/%s has a sidecar but its data file is gone; recomputing", stage, unit)
                return None
            if sidecar.data_bytes is not None and size != sidecar.data_bytes:
                logger.warning("%s/%s: its data file is not the one its sidecar describes (%d bytes, not %d); "
                               "recomputing", stage, unit, size, sidecar.data_bytes)
                return None
        return sidecar

    def remove_temporaries(self, stage: str) -> int:
        """Delete what interrupted writes left in the stage's folder. Only safe when no run is writing."""
        folder = self.stage_dir(stage)
        if not folder.is_dir():
            return 0
        stale = stale_temporaries(folder)
        for path in stale:
            path.unlink(missing_ok=True)
        if stale:
            logger.info("removed %d temporaries left by an interrupted run in %s", len(stale), folder)
        return len(stale)

