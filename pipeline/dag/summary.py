"""What a run did: per stage, samples, time and throughput; and every quarantined sample with its reason.

Counts of ok/quarantined/skipped samples cover the whole selection (units computed now and units
already up to date), so a re-run that has nothing to do still reports the quarantines on record and
the CLI can exit non-zero consistently. Times and throughput cover only the work done in this run;
`timing` splits the run's wall time into start-up (planning, workers), work and wrap-up (`timing.py`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Optional

from superflow.pipeline.dag.plan import ACTION_RUN, Plan
from superflow.pipeline.dag.stage import STATUS_OK, STATUS_QUARANTINED, STATUS_SKIPPED
from superflow.pipeline.dag.store import Sidecar
from superflow.pipeline.dag.task import TaskReport
from superflow.pipeline.dag.timing import RunTiming

logger = logging.getLogger(__name__)


SUMMARY_LEGEND = (
    "units run: computed in this run; current: already up to date (not re-run); samples run: given to the stage\n"
    "now (samples/s = samples run / wall s); ok / quar. / skip (whole selection): every selected sample's\n"
    "state after this run, computed now or earlier (skip: an earlier stage quarantined it, so this one never saw it)"
)


@dataclass(frozen=True)
class QuarantinedSample:
    """A sample a stage could not process (not those merely skipped downstream of it)."""

    stage: str
    unit: str
    sample_token: str
    reason: str


@dataclass(frozen=True)
class StageSummary:
    stage: str
    units_run: int  # computed in this run
    units_current: int  # already up to date
    samples_run: int  # samples given to the stage function in this run
    samples_ok: int  # over the whole selection, this run and earlier ones
    samples_quarantined: int
    samples_skipped: int
    compute_s: float  # summed task time of this run
    wall_s: float  # first task start to last task end in this run

    @property
    def samples_per_s(self) -> float:
        return self.samples_run / self.wall_s if self.wall_s > 0 else 0.0


@dataclass(frozen=True)
class RunSummary:
    """`quarantined` has one entry per (stage, sample): a bad record is met by every stage that reads
    it. `quarantined_samples` counts samples. `manifest` is the file the reasons are in."""

    stages: tuple[StageSummary, ...]
    quarantined: tuple[QuarantinedSample, ...]
    wall_s: float
    manifest: str = "manifest.parquet"
    timing: Optional[RunTiming] = None  # where wall_s went; set by run_pipeline
    dataset_outputs: tuple[str, ...] = ()  # the run's DatasetOutputs it wrote (by name); set by run_pipeline

    @property
    def ok(self) -> bool:
        """True when no selected sample is quarantined (the CLI exits non-zero otherwise)."""
        return not self.quarantined

    @property
    def quarantined_samples(self) -> dict[str, list[QuarantinedSample]]:
        """Sample token -> its quarantine entries (stages in run order), samples in first-seen order."""
        by_sample: dict[str, list[QuarantinedSample]] = {}
        for q in self.quarantined:
            by_sample.setdefault(q.sample_token, []).append(q)
        return by_sample

    def stage(self, name: str) -> StageSummary:
        for summary in self.stages:
            if summary.stage == name:
                return summary
        raise KeyError(f"stage {name!r} was not part of this run; it had {[s.stage for s in self.stages]}")

    def format(self, max_reasons: int = 20) -> str:
        """A plain-text table for logs."""
        lines = [f"{'':<24} {'units':^13} {'samples':>8} {'whole selection':^21}",
                 f"{'stage':<24} {'run':>5} {'current':>7} {'run':>8} {'ok':>7} {'quar.':>6} {'skip':>6} {'wall s':>8} {'samples/s':>9}"]
        for s in self.stages:
            lines.append(
                f"{s.stage:<24} {s.units_run:>5} {s.units_current:>7} {s.samples_run:>8} {s.samples_ok:>7} "
                f"{s.samples_quarantined:>6} {s.samples_skipped:>6} {s.wall_s:>8.2f} {s.samples_per_s:>9.2f}"
            )
        lines.append(SUMMARY_LEGEND)
        by_sample = self.quarantined_samples
        lines.append(f"total wall time {self.wall_s:.2f} s; {len(by_sample)} quarantined sample(s)")
        if self.timing is not None:
            lines.append(self.timing.format())
        for token, entries in list(by_sample.items())[:max_reasons]:
            first = entries[0]
            also = f" (also in {', '.join(q.stage for q in entries[1:])})" if len(entries) > 1 else ""
            lines.append(f"  quarantined {first.stage}/{first.unit}/{token}{also}: {first.reason}")
        if len(by_sample) > max_reasons:
            lines.append(f"  ... and {len(by_sample) - max_reasons} more (see {self.manifest})")
        return "\n".join(lines)


def summarize(
    plan: Plan,
    reports: Sequence[TaskReport],
    sidecars: Mapping[tuple[str, str], Sidecar],
    wall_s: float,
    timing: RunTiming | None = None,
) -> RunSummary:
    """Combine the plan, this run's reports and the selection's sidecars into a RunSummary."""
    by_stage: dict[str, list[TaskReport]] = {}
    for report in reports:
        by_stage.setdefault(report.stage, []).append(report)
    stages: list[StageSummary] = []
    quarantined: list[QuarantinedSample] = []
    for name in plan.selection.needed:
        tasks = [t for t in plan.tasks if t.stage == name]
        if not tasks:
            continue
        counts = dict.fromkeys((STATUS_OK, STATUS_QUARANTINED, STATUS_SKIPPED), 0)
        for task in tasks:
            sidecar = sidecars.get((name, task.unit.unit_id))
            for token, state in (sidecar.samples.items() if sidecar else ()):
                counts[state.status] += 1
                if state.status == STATUS_QUARANTINED:
                    quarantined.append(QuarantinedSample(name, task.unit.unit_id, token, state.reason or ""))
        runs = by_stage.get(name, [])
        stages.append(
            StageSummary(
                stage=name,
                units_run=sum(t.action == ACTION_RUN for t in tasks),
                units_current=sum(t.action != ACTION_RUN for t in tasks),
                samples_run=sum(r.samples for r in runs),
                samples_ok=counts[STATUS_OK],
                samples_quarantined=counts[STATUS_QUARANTINED],
                samples_skipped=counts[STATUS_SKIPPED],
                compute_s=sum(r.finished_at - r.started_at for r in runs),
                wall_s=(max(r.finished_at for r in runs) - min(r.started_at for r in runs)) if runs else 0.0,
            )
        )
    return RunSummary(stages=tuple(stages), quarantined=tuple(quarantined), wall_s=wall_s, timing=timing)
