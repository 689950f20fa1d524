"""The stage graph: stages ordered by their declared inputs and outputs, checked when it is built.

`build_graph` is where a malformed pipeline is caught (cycles, two stages writing one artifact, an
input nobody produces), long before any data is read. `StageGraph.select` cuts the graph the way
`--stage`, `--from-stage` and `--to-stage` ask.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

from superflow.pipeline.dag.codec import type_table
from superflow.pipeline.dag.stage import Stage
from superflow.pipeline.base.errors import StageError


@dataclass(frozen=True)
class Selection:
    """Which stages a run may compute.

    `targets` are the stages asked for (`--force` recomputes exactly these). `needed` is the targets
    plus everything upstream of them, in run order; an upstream stage only runs where its output is
    missing or stale and a target needs it.
    """

    targets: frozenset[str]
    needed: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class StageGraph:
    """Validated stages in a run order (each after the producers of its inputs). Build with `build_graph`."""

    stages: tuple[Stage, ...]
    external_inputs: frozenset[str]
    producers: Mapping[str, str]  # artifact name -> name of the stage that outputs it (do not mutate)
    external_outputs: frozenset[str] = frozenset()  # outputs written by a sink, not stored (see plan.ExternalOutput)
    stored_types: tuple[type, ...] = ()  # every dataclass type the stages' stored outputs hold (codec.py)
    intermediates: frozenset[str] = frozenset()  # stored outputs deleted once their readers are done (release.py)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.stages)

    def stage(self, name: str) -> Stage:
        """The stage called `name`; StageError listing the known names otherwise."""
        for stage in self.stages:
            if stage.name == name:
                return stage
        raise StageError(f"unknown stage {name!r}; known stages: {', '.join(self.names)}")

    def upstream(self, name: str) -> tuple[str, ...]:
        """Names of the stages whose outputs `name` reads directly, in run order."""
        wanted = {self.producers[i] for i in self.stage(name).inputs if i in self.producers}
        return tuple(n for n in self.names if n in wanted)

    def downstream(self, name: str) -> tuple[str, ...]:
        """Names of the stages that read an output of `name` directly, in run order."""
        return tuple(s.name for s in self.stages if name in self.upstream(s.name))

    def stored_outputs(self, name: str) -> tuple[str, ...]:
        """The outputs of stage `name` that go to the store (not through a sink)."""
        return tuple(o for o in self.stage(name).outputs if o not in self.external_outputs)

    def readers(self, artifact: str) -> tuple[str, ...]:
        """Names of the stages that read `artifact`, in run order."""
        return tuple(s.name for s in self.stages if artifact in s.inputs)

    def ancestors(self, name: str) -> frozenset[str]:
        return self._closure(name, self.upstream)

    def descendants(self, name: str) -> frozenset[str]:
        return self._closure(name, self.downstream)

    def select(self, *, stage: str | None = None, from_stage: str | None = None, to_stage: str | None = None) -> Selection:
        """The stages a run works on.

        No argument: every stage. `stage`: that stage (with what it needs). `from_stage`: that stage and
        everything downstream. `to_stage`: that stage and everything upstream. Both from and to: the
        stages on the paths between them.
        """
        if stage is not None and (from_stage is not None or to_stage is not None):
            raise StageError("--stage cannot be combined with --from-stage/--to-stage; use one or the other")
        if stage is not None:
            targets = {self.stage(stage).name}
        else:
            targets = set(self.names)
            if from_stage is not None:
                targets &= self.descendants(self.stage(from_stage).name) | {from_stage}
            if to_stage is not None:
                targets &= self.ancestors(self.stage(to_stage).name) | {to_stage}
            if not targets:
                raise StageError(f"no stage lies between --from-stage {from_stage!r} and --to-stage {to_stage!r}: {to_stage!r} does not depend on {from_stage!r}")
        needed = set(targets)
        for name in targets:
            needed |= self.ancestors(name)
        return Selection(targets=frozenset(targets), needed=tuple(n for n in self.names if n in needed))

    def _closure(self, name: str, step: Callable[[str], tuple[str, ...]]) -> frozenset[str]:
        seen: set[str] = set()
        todo = list(step(name))
        while todo:
            current = todo.pop()
            if current not in seen:
                seen.add(current)
                todo.extend(step(current))
        return frozenset(seen)


def build_graph(stages: Sequence[Stage], *, external_inputs: Collection[str] = (),
                external_outputs: Collection[str] = (), stored_types: Collection[type] = (),
                intermediates: Collection[str] = ()) -> StageGraph:
    """Check `stages` and order them so every stage comes after the producers of its inputs.

    `external_inputs` are the inputs no stage produces (for example "dataset"); the engine loads them.
    `external_outputs` are outputs that leave the store through a sink (for example the shard); no
    stage may read them. `stored_types` lists every dataclass type the stored outputs hold, nested ones
    included: the store writes and rebuilds those and no other (`codec.py`). `intermediates` are stored
    outputs that only feed later stages: a stage whose stored outputs all are has its data file deleted
    per unit once every stage reading them is done (`release.py`), unless the run keeps them.
    Ties keep the order in which `stages` are listed. Raises StageError on duplicate stage names,
    an artifact output by two stages (or also declared external), an input nobody provides, or a cycle.
    """
    externals = frozenset(external_inputs)
    producers: dict[str, str] = {}
    seen_names: set[str] = set()
    for stage in stages:
        if not isinstance(stage, Stage):
            raise StageError(f"build_graph expects Stage objects, got {type(stage).__name__}")
        if stage.name in seen_names:
            raise StageError(f"two stages are called {stage.name!r}; stage names must be unique")
        seen_names.add(stage.name)
        for output in stage.outputs:
            if output in externals:
                raise StageError(f"stage {stage.name!r} outputs {output!r}, which is also declared an external input")
            if output in producers:
                raise StageError(f"artifact {output!r} is output by both {producers[output]!r} and {stage.name!r}; each artifact needs exactly one producer")
            producers[output] = stage.name
    for stage in stages:
        for name in stage.inputs:
            if name not in producers and name not in externals:
                known = sorted(producers) + sorted(externals)
                raise StageError(f"stage {stage.name!r} reads {name!r}, which no stage outputs and is not an external input; known artifacts: {', '.join(known) or '(none)'}")
    sinks = frozenset(external_outputs)
    for stage in stages:
        read = sinks & set(stage.inputs)
        if read:
            raise StageError(f"stage {stage.name!r} reads {sorted(read)}, which leave the store through a sink; read another output")
    unknown = sorted(sinks - set(producers))
    if unknown:
        raise StageError(f"external outputs {unknown} are produced by no stage")
    _check_intermediates(stages, frozenset(intermediates), producers, sinks)
    ordered = _topological_order(stages, producers)
    type_table(stored_types)  # StageError for anything but a dataclass type
    return StageGraph(stages=ordered, external_inputs=externals, producers=dict(producers), external_outputs=sinks,
                      stored_types=tuple(stored_types), intermediates=frozenset(intermediates))


def _check_intermediates(stages: Sequence[Stage], intermediates: frozenset[str], producers: Mapping[str, str],
                         sinks: frozenset[str]) -> None:
    """StageError for an intermediate no stage stores or no stage reads (deleting it would lose it)."""
    read = {name for stage in stages for name in stage.inputs}
    for name in sorted(intermediates):
        if name not in producers or name in sinks:
            raise StageError(f"intermediate {name!r} is not a stored output of any stage; list only stored outputs")
        if name not in read:
            raise StageError(f"intermediate {name!r} is read by no stage, so deleting it would lose it; "
                             "leave it out of the intermediates")


def _topological_order(stages: Sequence[Stage], producers: Mapping[str, str]) -> tuple[Stage, ...]:
    """Kahn's algorithm, picking the earliest-listed ready stage first so the order is predictable."""
    deps = {s.name: {producers[i] for i in s.inputs if i in producers} for s in stages}
    done: list[Stage] = []
    placed: set[str] = set()
    pending = list(stages)
    while pending:
        ready = next((s for s in pending if deps[s.name] <= placed), None)
        if ready is None:
            raise StageError(f"the stage graph has a cycle: {' -> '.join(_find_cycle(deps, {s.name for s in pending}))}")
        done.append(ready)
        placed.add(ready.name)
        pending.remove(ready)
    return tuple(done)


def _find_cycle(deps: Mapping[str, set[str]], remaining: set[str]) -> list[str]:
    """One cycle among `remaining` stages (each has an unplaced dependency), as a closed path."""
    path: list[str] = []
    current = min(remaining)
    while current not in path:
        path.append(current)
        current = min(d for d in deps[current] if d in remaining)
    cycle = path[path.index(current):] + [current]
    return list(reversed(cycle))  # producers first reads like data flow: a -> b -> a
