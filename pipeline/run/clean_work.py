"""`clean_work`: release what an existing OUT/work keeps that no later stage needs (the intermediates of
units whose shard is written and verified), for a folder written with `--keep-intermediates` or by a
version that kept everything. What a run does after each task (`superflow.pipeline.dag.release`),
done over the whole store, under the output folder's lock.

Only the store's sidecars are read (not the dataset nor the config): an output is released when every
stage reading it recorded this very output's fingerprint as its input and is itself in place, and the
unit's group is the one its write task recorded. Anything else (a stale or interrupted unit) is left as
it is, for the next run to reuse.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.dag import ArtifactStore, ExternalOutput, WorkUnit
from superflow.pipeline.dag.lock import output_lock
from superflow.pipeline.dag.release import release_units
from superflow.pipeline.run.graph import layout_named
from superflow.pipeline.run.out_folder import WORK_DIR, folder_layouts
from superflow.pipeline.run.outputs import SHARD, GroupSink

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CleanResult:
    """What `clean_work` did: outputs released, and OUT/work's size before and after (bytes)."""

    released: int
    bytes_before: int
    bytes_after: int


def folder_bytes(folder: Path) -> int:
    """The bytes of the regular files under `folder` (links not followed; 0 when it does not exist)."""
    return sum(p.lstat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink()) if folder.is_dir() else 0


def clean_work(out: str | Path) -> CleanResult:
    """Release every consumed intermediate under OUT/work; holds `OUT/.lock` meanwhile.

    Raises:
        StageError: OUT has no work folder, or holds no single layout.
        OutputLockedError: another run holds the folder.
    """
    out = Path(out).absolute()
    work = out / WORK_DIR
    if not (work / "stages").is_dir():
        raise StageError(f"{out} has no work folder ({work}/stages): nothing to clean; is --out the folder a "
                         "superflow-pipeline run wrote?")
    with output_lock(out):
        layouts = folder_layouts(out)
        if len(layouts) != 1:
            raise StageError(f"{out}: cannot tell which layout it holds (found {sorted(layouts) or 'none'}); "
                             "run superflow-pipeline run on it once, which records it in work/layout.json")
        spec = layout_named(layouts.pop())
        graph = spec.graph()
        store = ArtifactStore(work, types=spec.stored_types)
        sink = GroupSink(str(out))
        sinks = {SHARD: ExternalOutput(write=sink.write, present=sink.present)}
        before = folder_bytes(work)
        released = release_units(graph, store, sinks, _stored_units(store, graph.names))
        after = folder_bytes(work)
    logger.info("%s: released %d intermediate output(s), %d -> %d bytes", work, released, before, after)
    return CleanResult(released=released, bytes_before=before, bytes_after=after)


def _stored_units(store: ArtifactStore, stages: tuple[str, ...]) -> list[WorkUnit]:
    """Every unit some stage's sidecar describes, with the samples that sidecar lists."""
    units: dict[str, WorkUnit] = {}
    for stage in stages:
        folder = store.stage_dir(stage)
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
            sidecar = store.read_sidecar(stage, path.stem)
            if sidecar is not None and sidecar.unit not in units and sidecar.samples:
                units[sidecar.unit] = WorkUnit(sidecar.unit, sidecar.unit.rsplit("-", 1)[0], tuple(sidecar.samples))
    return list(units.values())
