"""Releasing intermediates: a stage output that only feeds later stages is deleted, unit by unit, as
soon as every stage reading it is done, so the work store holds little more than the units in flight.

A graph names its intermediates (`build_graph(intermediates=...)`); a stage whose stored outputs all
are is *releasable*. Its data file for a unit is deleted once every stage reading it has consumed it:
the reader's sidecar records this very output's fingerprint among its inputs, its own data file is in
place or released, and what its sinks wrote is still in place (`ExternalOutput.present`: for a shard,
written and verified). The sidecar stays, marked `released` (written before the data file goes, so a
kill in between leaves a released sidecar and a file the next release deletes), and the stage counts
as up to date: a plain re-run does nothing, and only a task that runs and reads it (a deleted shard
rebuilt, `--force` of a reader) recomputes it (`plan.make_plan`).

Every check reads sidecars only, never the plan, so an existing store can be released after the fact
(`release_store`) as well as during a run (`release_inputs`, after each task).
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Iterable, Mapping
from dataclasses import replace

from superflow.pipeline.dag.graph import StageGraph
from superflow.pipeline.dag.plan import ExternalOutput, sinks_in_place
from superflow.pipeline.dag.store import ArtifactStore
from superflow.pipeline.dag.units import WorkUnit

logger = logging.getLogger(__name__)


def release_inputs(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], stage: str,
                   unit: WorkUnit, *, keep: Collection[str] = ()) -> int:
    """After `stage` finished on `unit`: release every stage it reads whose readers are all done (not
    those in `keep`); how many data files were deleted."""
    return sum(release(graph, store, sinks, up, unit) for up in graph.upstream(stage) if up not in keep)


def release_units(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput],
                  units: Iterable[WorkUnit], *, keep: Collection[str] = ()) -> int:
    """Release every releasable stage output of `units` that has been consumed (not the stages in
    `keep`); how many data files were deleted."""
    names = [n for n in graph.names if graph.releasable(n) and n not in keep]
    count = sum(release(graph, store, sinks, name, unit) for unit in units for name in names)
    if count:
        logger.info("released %d consumed intermediate file(s) under %s", count, store.root)
    return count


def release(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], stage: str,
            unit: WorkUnit) -> bool:
    """Delete `stage`'s data file for `unit` if the stage is releasable and every reader consumed it."""
    if not graph.releasable(stage):
        return False
    sidecar = store.read_sidecar(stage, unit.unit_id)
    if sidecar is None or not sidecar.has_data:
        return False
    path = store.data_path(stage, unit.unit_id)
    if not sidecar.released:
        readers = graph.downstream(stage)
        if not readers or not all(_consumed(graph, store, sinks, stage, sidecar.fingerprint, r, unit) for r in readers):
            return False
        store.write_sidecar(replace(sidecar, released=True))
    if not path.exists():
        return False
    path.unlink()
    logger.debug("released %s", path)
    return True


def _consumed(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], stage: str,
              fingerprint: str, reader: str, unit: WorkUnit) -> bool:
    """Whether `reader` is done on `unit` with `stage`'s output of `fingerprint` as its input."""
    sidecar = store.read_sidecar(reader, unit.unit_id)
    if sidecar is None:
        return False
    names = [n for n in graph.stage(reader).inputs if graph.producers.get(n) == stage]
    if any(sidecar.inputs.get(n) != fingerprint for n in names):
        return False  # it read another version of the output (or none): it may still need this one
    if sidecar.has_data and not sidecar.released and not store.data_path(reader, unit.unit_id).exists():
        return False  # its own output is gone: recomputing it reads this one again
    return sinks_in_place(graph, reader, unit, sidecar, sinks, log=False)
