"""`config_mismatches`: does `OUT/config.yaml` describe the config the shards were made with?

Two runs on one output folder (or a hand-edited config.yaml) can leave a config.yaml that describes
another config than the one the shards were built from. The manifest keeps, per (sample, stage), the
fingerprint the output was made with; this module recomputes every fingerprint from config.yaml
exactly as `superflow-pipeline run` would plan it and compares. Recomputing needs the dataset that
config.yaml names (its scene list and whatever the fingerprints cover); when that cannot be read, the
check is skipped with a note rather than reported as a problem.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.dag import ArtifactStore, make_plan
from superflow.pipeline.dag.units import WorkUnit, limit_units
from superflow.pipeline.run.graph import pipeline_graph
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry
from superflow.pipeline.run.preprocess import WORK_DIR, open_run_dataset, plan_units, resolve_layout, run_externals
from superflow.pipeline.run.settings import PipelineConfig
from superflow.schemas.config import resolve_config
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)

CONFIG_FILE = "config.yaml"


@dataclass(frozen=True)
class ProvenanceCheck:
    """problems: config.yaml disagrees with the fingerprints; notes: why the check could not run."""

    problems: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def config_mismatches(out: Path, manifest: Sequence[Mapping[str, Any]],
                      adapters: Sequence[AdapterEntry] = ADAPTERS) -> ProvenanceCheck:
    """Compare the manifest's per-(sample, stage) fingerprints with those config.yaml gives (its dataset
    opened through `adapters`).

    At most one problem: the earliest stage (in graph order) whose outputs were made with another
    config, with its config keys and how many later stages differ too.
    """
    path = out / CONFIG_FILE
    if not path.is_file():
        return ProvenanceCheck(problems=(f"{path} is missing: every output folder holds the resolved config of "
                                         "the run that made it; re-run superflow-pipeline run --out with the config you intend",))
    try:
        config = resolve_config(PipelineConfig, path)
    except SuperFlowError as err:
        return ProvenanceCheck(problems=(f"{path} is not a pipeline config: {err}",))
    try:
        config, dataset = open_run_dataset(config, adapters)
        layout = resolve_layout(config, dataset)
        all_units = plan_units(config, dataset, layout)
        externals, _ = run_externals(config, out.absolute(), all_units, dataset, layout=layout)
        units = _as_run(all_units, {record["sample_token"] for record in manifest})
        graph = pipeline_graph(layout)
        plan = make_plan(graph, units, config=config, store=ArtifactStore(out / WORK_DIR), externals=externals,
                         selection=graph.select())
    except (SuperFlowError, OSError) as err:
        return ProvenanceCheck(notes=(f"config.yaml not checked against the shards' fingerprints: the dataset it "
                                      f"names cannot be read here ({err})",))
    unit_of = {token: unit.unit_id for unit in units for token in unit.samples}
    differing: dict[str, int] = {}
    unknown: list[str] = []
    for record in manifest:
        token, stage = record["sample_token"], record["stage"]
        if token not in unit_of:
            unknown.append(token)
            continue
        if plan.fingerprints.get((stage, unit_of[token])) != record["fingerprint"]:
            differing[stage] = differing.get(stage, 0) + 1
    problems: list[str] = []
    if unknown:
        problems.append(f"{path}: {len(set(unknown))} sample(s) of manifest.parquet (e.g. {unknown[0]}) are not in the "
                        "dataset and scenes config.yaml describes: config.yaml is not the config these shards were made "
                        "with (written by another run?); re-run superflow-pipeline run --out with the config you intend")
    if differing:
        order = [s.name for s in graph.stages if s.name in differing]
        first = graph.stage(order[0])
        keys = ", ".join(first.config_keys) or "no config keys (its inputs or code version differ)"
        later = f"; {len(order) - 1} later stage(s) differ too ({', '.join(order[1:])})" if len(order) > 1 else ""
        problems.append(f"{path} does not match the fingerprints the shards were made with: stage '{first.name}' "
                        f"({differing[first.name]} sample(s); its config keys: {keys}) was made with another config or "
                        f"other inputs{later}. config.yaml was probably written by another run on this folder: re-run "
                        "superflow-pipeline run --out with the config you intend (only the differing stages recompute)")
    logger.info("config.yaml checked against %d manifest record(s): %d problem(s)", len(manifest), len(problems))
    return ProvenanceCheck(problems=tuple(problems))


def _as_run(units: tuple[WorkUnit, ...], tokens: set[str]) -> tuple[WorkUnit, ...]:
    """The units as the run that wrote the manifest planned them: a `--limit N` run covers exactly the
    first N samples in unit order (the last unit cut short, which changes its fingerprints)."""
    order = [t for unit in units for t in unit.samples]
    n = len(tokens)
    if 0 < n < len(order) and set(order[:n]) == tokens:
        return limit_units(units, n)
    return units
