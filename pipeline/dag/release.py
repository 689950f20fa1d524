"""Releasing intermediates: a stored output that only feeds later stages is deleted, unit by unit, as
soon as every stage reading it is done, so the work store holds little more than the units in flight.

A graph names its intermediates (`build_graph(intermediates=...)`). An intermediate of a unit is
released once every stage reading it has consumed it: the reader's sidecar records this very output's
fingerprint among its inputs, the reader's own data file is in place, and what its sinks wrote is still
in place (`ExternalOutput.present`: for a shard, written and verified). The producer's data file is
then rewritten without it (say, a sample's feature sums once they are pooled, its superpixels kept for
another reader), or deleted with its last output. A rewritten file comes before its sidecar, so a kill
in between leaves a file whose size the sidecar does not record: the stage is recomputed, never read
wrong; the sidecar that releases the last output comes before the deletion, so a kill in between leaves
a file the next release deletes. A released output does not make its stage stale: a plain
re-run does nothing, and only a task that runs and reads it (a deleted shard rebuilt, `--force` of a
reader) recomputes it (`plan.make_plan`).

Every check reads sidecars only, never the plan, so an existing store can be released after the fact
(`release_units`) as well as during a run (`release_inputs`, after each task).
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
                   unit: WorkUnit, *, keep: Collection[str] = (), pending: Collection[tuple[str, str]] = ()) -> int:
    """After `stage` finished on `unit`: release what it read that every reader has consumed (not the
    outputs of the stages in `keep`); `pending` are the (stage, unit id) tasks of the run still to
    run, whose sidecars, from an earlier run, say nothing of what they will read. How many outputs
    were released."""
    return sum(release(graph, store, sinks, up, unit, pending=pending) for up in graph.upstream(stage) if up not in keep)


def release_units(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput],
                  units: Iterable[WorkUnit], *, keep: Collection[str] = ()) -> int:
    """Release every consumed intermediate of `units` (not the outputs of the stages in `keep`); how
    many outputs were released."""
    names = [n for n in graph.names if set(graph.stored_outputs(n)) & graph.intermediates and n not in keep]
    count = sum(release(graph, store, sinks, name, unit) for unit in units for name in names)
    if count:
        logger.info("released %d consumed intermediate output(s) under %s", count, store.root)
    return count


def release(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], stage: str,
            unit: WorkUnit, *, pending: Collection[tuple[str, str]] = ()) -> int:
    """Release `stage`'s intermediates of `unit` that every reader consumed; how many were released."""
    sidecar = store.read_sidecar(stage, unit.unit_id)
    path = store.data_path(stage, unit.unit_id)
    if sidecar is not None and sidecar.released and not sidecar.has_data and path.exists():
        path.unlink()  # a kill between the sidecar that says every output is released and the deletion
        return 0
    if sidecar is None or not sidecar.has_data or store.done(stage, unit.unit_id, sidecar.fingerprint) is None:
        return 0  # nothing stored, or its file is gone or replaced: the plan recomputes it where it is read
    if sidecar.version != graph.stage(stage).version:
        # Written by another version of the stage, whose outputs may not be this version's (a store from
        # before an upgrade): stale, so never read again, and recomputed by the next run that needs it.
        logger.debug("%s/%s: written by version %d of the stage (now %d); left for the next run to recompute",
                     stage, unit.unit_id, sidecar.version, graph.stage(stage).version)
        return 0
    stored = graph.stored_outputs(stage)
    consumed = [o for o in stored if o in graph.intermediates and o not in sidecar.released
                and all((r, unit.unit_id) not in pending and _consumed(graph, store, sinks, stage, sidecar.fingerprint, r, unit)
                        for r in graph.readers(o))]
    if not consumed:
        return 0
    released = tuple(o for o in stored if o in sidecar.released or o in consumed)
    kept = [o for o in stored if o not in released]
    if kept:
        values = store.read_outputs(stage, unit.unit_id, kept)
        size = store.write_outputs(stage, unit.unit_id, values).stat().st_size
        store.write_sidecar(replace(sidecar, released=released, data_bytes=size))
    else:
        store.write_sidecar(replace(sidecar, released=released, has_data=False, data_bytes=None))
        path.unlink(missing_ok=True)
    logger.debug("%s/%s: released %s", stage, unit.unit_id, ", ".join(consumed))
    return len(consumed)


def _consumed(graph: StageGraph, store: ArtifactStore, sinks: Mapping[str, ExternalOutput], stage: str,
              fingerprint: str, reader: str, unit: WorkUnit) -> bool:
    """Whether `reader` is done on `unit` with `stage`'s outputs of `fingerprint` as its inputs."""
    sidecar = store.read_sidecar(reader, unit.unit_id)
    if sidecar is None:
        return False
    names = [n for n in graph.stage(reader).inputs if graph.producers.get(n) == stage]
    if any(sidecar.inputs.get(n) != fingerprint for n in names):
        return False  # it read another version of the output (or none): it may still need this one
    if store.done(reader, unit.unit_id, sidecar.fingerprint) is None:
        return False  # its own data file is gone or replaced: recomputing it reads this one again
    return sinks_in_place(graph, reader, unit, sidecar, sinks, log=False)
