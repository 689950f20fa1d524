"""The output folder as a whole, around a run (under the lock): what may be written there and what may be
removed from it.

- **One layout per folder.** OUT holds the groups of one layout, `shards` or `scans`, never both: a
  run of the other layout into it is refused with the command that would be needed (`check_layout`),
  instead of deleting the other layout's groups. Which layout OUT holds is recorded in
  `OUT/work/layout.json` by the first run; for a folder made before that record, it is read from the
  stage folders of its work store and from frames.parquet.
- **Never inside the dataset.** An --out equal to or inside the dataroot is refused (`check_out_folder`):
  the run would write next to, and could remove, the dataset's own files.
- **Only what the project wrote is removed, never through a link.** Stale groups (written by an earlier
  run over more scenes or another split) are removed only when the project's records say it wrote that
  very group (its path and metadata digest, `outputs.GroupSink`: kept in each write task's sidecar and,
  since a later run may reuse a unit's id for another group, gathered into `OUT/work/groups.json` at the
  start and end of every run), at WARNING; anything else under OUT/shards (a user's folder, a link) is
  left alone and named. Nothing is removed through a symbolic link, and a link where a group goes is
  refused with its real reason (`outputs.refuse_link`).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Collection
from pathlib import Path

import pyarrow.parquet as pq

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.graph import LAYOUTS, Layout
from superflow.pipeline.run.outputs import SHARD, metadata_digest
from superflow.schemas import SCANS_DIR, SHARD_DIR
from superflow.schemas.atomic import atomic_write_bytes, stale_temporaries
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

WORK_DIR = "work"
LAYOUT_RECORD = "layout.json"
LAYOUT_FORMAT = "superflow.output-layout"
GROUPS_RECORD = "groups.json"
GROUPS_FORMAT = "superflow.written-groups"
GROUP_FOLDERS = {"shards": SHARD_DIR, "scans": SCANS_DIR}  # layout -> the folder its groups go in


def check_out_folder(out: Path, dataroot: str | os.PathLike[str]) -> None:
    """ConfigError when `out` is the dataroot or lies inside it (compared resolved: links followed)."""
    root, target = Path(dataroot).resolve(), out.resolve()
    if target == root or root in target.parents:
        raise ConfigError(f"--out {out} is {'the dataroot' if target == root else 'inside the dataroot'} {root}: the "
                          "run would write next to the dataset's own files (and remove stale groups there); use an "
                          f"--out outside it, e.g. {root.parent / (root.name + '-superflow')}")


def folder_layouts(out: Path) -> set[str]:
    """The layouts whose outputs `out` holds: its record, else what its work store and frames.parquet show."""
    record = out / WORK_DIR / LAYOUT_RECORD
    try:
        raw = json.loads(record.read_text(encoding="utf-8"))
        if isinstance(raw, dict) and raw.get("format") == LAYOUT_FORMAT and raw.get("layout") in GROUP_FOLDERS:
            return {raw["layout"]}
        logger.warning("ignoring %s: not a layout record", record)
    except FileNotFoundError:
        pass
    except (OSError, ValueError) as exc:
        logger.warning("ignoring %s (%s)", record, exc)
    return _layouts_from_stages(out) | _layouts_from_frames(out)


def _layouts_from_stages(out: Path) -> set[str]:
    stages = out / WORK_DIR / "stages"
    present = {p.name for p in stages.iterdir() if p.is_dir()} if stages.is_dir() else set()
    shared = set.intersection(*({s.name for s in layout.stages} for layout in LAYOUTS))
    return {layout.name for layout in LAYOUTS if present & ({s.name for s in layout.stages} - shared)}


def _layouts_from_frames(out: Path) -> set[str]:
    try:
        shards = pq.read_table(out / "frames.parquet", columns=["shard"]).column("shard").to_pylist()
    except (OSError, KeyError, ValueError):
        return set()
    folders = {str(s).split("/", 1)[0] for s in shards if s}
    return {layout for layout, folder in GROUP_FOLDERS.items() if folder in folders}


def check_layout(out: Path, layout: str) -> None:
    """Refuse to write `layout` into a folder that holds the other layout; record the layout otherwise.

    Raises:
        ConfigError: naming the layout `out` holds and the commands that would be needed.
    """
    found = folder_layouts(out) - {layout}
    if found:
        other = sorted(found)[0]
        again = "superflow-pipeline scans ..., or run ... output.layout=scans" if other == "scans" else \
            "superflow-pipeline run ... output.layout=shards"
        raise ConfigError(
            f"{out} holds the {other} layout ({out / GROUP_FOLDERS[other]}/), and this run would write the {layout} "
            f"layout into it: two layouts never share one output folder. To update the {other} output, run "
            f"{again}; to write the {layout} layout, use another --out (or remove {out} first: rm -r {out})")
    record = out / WORK_DIR / LAYOUT_RECORD
    if not record.is_file():
        text = json.dumps({"format": LAYOUT_FORMAT, "layout": layout}) + "\n"
        atomic_write_bytes(record, text.encode("utf-8"))


def remove_interrupted_writes(out: Path) -> int:
    """Delete the hidden temporaries a killed run left in OUT and its group folders (not through a link).
    Only with the lock held."""
    removed = 0
    for folder in (out, *(out / name for name in GROUP_FOLDERS.values())):
        if folder.is_symlink():
            logger.warning("%s is a symbolic link: the temporaries in it are not removed through it", folder)
            continue
        for path in stale_temporaries(folder) if folder.is_dir() else ():
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
            removed += 1
    if removed:
        logger.info("removed %d temporaries left by an interrupted run in %s", removed, out)
    return removed


def written_groups(store: ArtifactStore, spec: Layout) -> dict[str, set[str]]:
    """Group path (relative to OUT) -> the metadata digests the write tasks' sidecars record writing there."""
    stage = spec.graph().producers[SHARD]
    records: dict[str, set[str]] = {}
    folder = store.stage_dir(stage)
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
        sidecar = store.read_sidecar(stage, path.stem)
        record = (sidecar.sinks or {}).get(SHARD) if sidecar is not None else None
        if isinstance(record, dict) and isinstance(record.get("path"), str):
            records.setdefault(record["path"], set()).add(str(record.get("zarr_json_sha256")))
    return records


def _read_groups_record(path: Path) -> dict[str, set[str]]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        logger.warning("ignoring %s (%s): groups it listed are left alone", path, exc)
        return {}
    groups = raw.get("groups") if isinstance(raw, dict) and raw.get("format") == GROUPS_FORMAT else None
    if not isinstance(groups, dict):
        logger.warning("ignoring %s: not a record of written groups", path)
        return {}
    return {str(k): {str(d) for d in v} for k, v in groups.items() if isinstance(v, list)}


def _write_groups_record(path: Path, groups: dict[str, set[str]]) -> None:
    text = json.dumps({"format": GROUPS_FORMAT, "groups": {k: sorted(v) for k, v in sorted(groups.items())}}, indent=1)
    atomic_write_bytes(path, text.encode("utf-8") + b"\n")


def record_written_groups(out: Path, spec: Layout) -> dict[str, set[str]]:
    """Gather what the write tasks' sidecars record into OUT/work/groups.json (kept there, since a later
    run may overwrite a sidecar); every group the project's records say it wrote."""
    path = out / WORK_DIR / GROUPS_RECORD
    known = _read_groups_record(path)
    found = written_groups(ArtifactStore(out / WORK_DIR), spec)
    merged = {k: known.get(k, set()) | found.get(k, set()) for k in set(known) | set(found)}
    if merged != known:
        _write_groups_record(path, merged)
    return merged


def remove_stale_groups(out: Path, spec: Layout, current: Collection[str]) -> int:
    """Delete the groups of the layout's folder that no unit of this run writes and that a write task's
    sidecar records writing (an earlier run over more scenes, or another split, left them; frames.parquet
    no longer lists them). Everything else there is left alone and named; nothing is removed through a link."""
    name = GROUP_FOLDERS[spec.name]
    folder = out / name
    if folder.is_symlink():
        logger.warning("%s is a symbolic link: no stale group is removed through it", folder)
        return 0
    if not folder.is_dir():
        return 0
    records = record_written_groups(out, spec)
    removed = 0
    for path in sorted(p for p in folder.iterdir() if not p.name.startswith(".")):
        relative = f"{name}/{path.name}"
        if relative in current:
            continue
        if path.is_symlink() or not path.is_dir():
            logger.warning("leaving %s alone: not a folder this pipeline writes (a link or a file)", path)
        elif metadata_digest(path) not in records.get(relative, set()):
            logger.warning("leaving %s alone: no record of this pipeline writing it", path)
        else:
            logger.warning("removing %s: written by an earlier run, and no unit of this run writes it", path)
            shutil.rmtree(path)
            removed += 1
    # What is left to remember: the groups this run's units write, as they are now.
    kept = {rel: {d} for rel in current if (d := metadata_digest(out / rel)) is not None and d in records.get(rel, set())}
    _write_groups_record(out / WORK_DIR / GROUPS_RECORD, kept)
    return removed
