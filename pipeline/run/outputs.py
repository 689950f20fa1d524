"""Where a run's outputs go, and what writes those that leave the engine's store (`graph.Layout.sinks`
and `Layout.dataset_outputs`):

    shard_path    the run input naming each unit's group: OUT/shards/shard-NNNNN.zarr (layout shards) or
                  OUT/scans/scan-NNNNN.zarr (layout scans)                                      `ShardPaths`
    shard         the unit sink: each unit's `GroupContent`, written atomically by its spec     `GroupSink`
    frames        the dataset output: every unit's frame rows, and a row per quarantined sample,
                  merged into OUT/frames.parquet, with the engine's per-stage records in
                  OUT/manifest.parquet (the training contract's two tables)                     `FramesTables`

What the sink wrote is recorded in the write task's sidecar (`GroupSink.write`'s record: the group's
path and the SHA-256 of its `zarr.json`), so the write task is up to date only while that very group is
in place (a deleted or replaced group is written again by a plain re-run), and the project removes only
groups its own records say it wrote (`out_folder.py`). Groups are written as real folders, never
through a symbolic link.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.dag import ExternalInput, WorkUnit
from superflow.schemas import FRAMES, MANIFEST, FrameRow, frames_columns, scans_relpath, shard_relpath, spec_by_id, write_group, write_table
from superflow.schemas.packing import GroupContent

GROUP_METADATA = "zarr.json"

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


def metadata_digest(group: Path) -> str | None:
    """The SHA-256 of a group's `zarr.json` (None when there is none to read): what tells the group a
    run wrote from another one at the same path."""
    try:
        return hashlib.sha256((group / GROUP_METADATA).read_bytes()).hexdigest()
    except OSError:
        return None


def refuse_link(path: Path, root: Path) -> None:
    """StageError when `path` (a group's place under `root`) or a folder between them is a symbolic link."""
    for place in (path, *(p for p in path.parents if root in p.parents)):
        if place.is_symlink():
            raise StageError(f"{place} is a symbolic link (to {place.readlink()}): the pipeline writes its groups as "
                             f"real folders under {root} and never through a link; remove the link (rm {place}, "
                             "which leaves what it points to alone) and run the same command again")


@dataclass(frozen=True)
class GroupSink:
    """Writes the "shard" output, a `GroupContent`, under the output root (atomically, by its spec), and
    tells whether a group it wrote is still in place (`present`, the engine's up-to-date check)."""

    root: str

    def write(self, unit: WorkUnit, content: GroupContent | None) -> dict[str, str] | None:
        """Write the unit's group; its record (path relative to the root, the metadata's digest)."""
        if content is None:  # every sample quarantined upstream: no group
            return None
        path = Path(self.root) / content.path
        refuse_link(path, Path(self.root))
        write_group(path, spec_by_id(content.spec_id), content.arrays, content.attrs)
        return {"path": content.path, "zarr_json_sha256": metadata_digest(path) or ""}

    def present(self, unit: WorkUnit, record: Any) -> bool:
        """Whether the group `record` describes is still the one at its path (a real folder)."""
        if not isinstance(record, dict) or not isinstance(record.get("path"), str):
            return False
        path = Path(self.root) / record["path"]
        return path.is_dir() and not path.is_symlink() and metadata_digest(path) == record.get("zarr_json_sha256")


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
