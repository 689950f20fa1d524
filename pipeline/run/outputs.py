"""Where a run's outputs go, and what writes those that leave the engine's store (`graph.Layout.sinks`
and `Layout.dataset_outputs`):

    shard_path    the run input naming each unit's group: OUT/shards/shard-NNNNN.zarr (layout shards) or
                  OUT/scans/scan-NNNNN.zarr (layout scans)                                      `ShardPaths`
    shard         the unit sink: each unit's `GroupContent`, written atomically by its spec     `GroupSink`
    frames        the dataset output: every unit's frame rows, and a row per quarantined sample,
                  merged into OUT/frames.parquet, with the engine's per-stage records in
                  OUT/manifest.parquet (the training contract's two tables)                     `FramesTables`
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.dag import ExternalInput, WorkUnit
from superflow.schemas import FRAMES, MANIFEST, FrameRow, frames_columns, scans_relpath, shard_relpath, spec_by_id, write_group, write_table
from superflow.schemas.packing import GroupContent

SHARD_PATH = "shard_path"
SHARD = "shard"
FRAMES_OUTPUT = "frames"


@dataclass(frozen=True)
class ShardPaths:
    """Where each unit's group goes: `load(unit) -> "shards/shard-00003.zarr"` (relative to OUT).

    Groups are numbered by unit order over the whole dataset, so `--limit` keeps the names stable.
    The fingerprint is the relative path: moving the output folder invalidates nothing.
    """

    paths: tuple[tuple[str, str], ...]  # (unit_id, relative path)

    @classmethod
    def of(cls, units: Sequence[WorkUnit], layout: str) -> ShardPaths:
        relpath = scans_relpath if layout == "scans" else shard_relpath
        return cls(tuple((u.unit_id, relpath(i)) for i, u in enumerate(units)))

    def load(self, unit: WorkUnit) -> str:
        return dict(self.paths)[unit.unit_id]

    def fingerprint(self, unit: WorkUnit) -> str:
        return dict(self.paths)[unit.unit_id]

    def external(self, name: str, *, per_sample: bool = False) -> ExternalInput:
        """The graph input `name` (a layout's `RunInput` from the output folder): only `shard_path`."""
        if name != SHARD_PATH or per_sample:
            raise StageError(f"the output folder gives no input {name!r}; it gives {SHARD_PATH!r} once per unit")
        return ExternalInput(load=self.load, fingerprint=self.fingerprint)


@dataclass(frozen=True)
class GroupSink:
    """Writes the "shard" output, a `GroupContent`, under the output root (atomically, by its spec)."""

    root: str

    def write(self, unit: WorkUnit, content: GroupContent | None) -> None:
        if content is not None:
            write_group(Path(self.root) / content.path, spec_by_id(content.spec_id), content.arrays, content.attrs)


@dataclass(frozen=True)
class FramesTables:
    """Writes the dataset output "frames": OUT/frames.parquet (the units' frame rows in unit order, and
    for each sample no row names, a quarantined row with the reason of the first stage that quarantined
    it) and OUT/manifest.parquet (the engine's records with each written group's path)."""

    root: str
    dataset: str  # what a quarantined row names as its dataset (the adapter's name)
    backend: str  # its superpixel backend ("" in the scans layout)
    shards: ShardPaths

    def write(self, units: Sequence[WorkUnit], frames: Mapping[str, Any], manifest: Sequence[Mapping[str, Any]]) -> None:
        reasons: dict[str, str] = {}
        for row in manifest:
            if row["status"] == "quarantined" and row["sample_token"] not in reasons:
                # The typed stages already start their reasons with the stage name; do not repeat it.
                reason = row["reason"] or ""
                reasons[row["sample_token"]] = reason if reason.startswith(f"{row['stage']}:") else f"{row['stage']}: {reason}"
        rows: list[FrameRow] = []
        for unit in units:
            # A unit whose samples were all quarantined upstream stores no rows: all of its rows are
            # quarantined ones, and the other units' frames are written all the same.
            by_token = {r.sample_token: r for r in frames[unit.unit_id] or []}
            for token in unit.samples:
                rows.append(by_token[token] if token in by_token else FrameRow.quarantined(
                    token, reasons.get(token, "skipped: an upstream stage quarantined it"), dataset=self.dataset,
                    scene_name=unit.scene, superpixel_backend=self.backend))
        write_table(Path(self.root) / "frames.parquet", FRAMES, frames_columns(rows))
        shard_of = dict(self.shards.paths)
        write_table(Path(self.root) / "manifest.parquet", MANIFEST, {
            "sample_token": [r["sample_token"] for r in manifest],
            "stage": [r["stage"] for r in manifest],
            "fingerprint": [r["fingerprint"] for r in manifest],
            "status": ["ok" if r["status"] == "ok" else "quarantined" for r in manifest],
            "reason": [r["reason"] if r["status"] != "ok" else None for r in manifest],
            "shard": [shard_of.get(r["unit"]) if r["stage"] == "write" and r["status"] == "ok" else None for r in manifest],
        })
