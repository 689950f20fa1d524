"""Where a run's wall time went before, during and after its tasks: the fixed cost made visible.

Every figure is a difference of real `time.time()` stamps taken by the engine (run start, plan made,
first worker up) and by the tasks themselves (`TaskReport.started_at` / `finished_at`), so the parts
add up to the run's wall time:

    started ── planning ──> planned ── workers ──> ready ── dispatch ──> first task ── work ──> last task ── wrap-up ──> finished

"workers" is only the wait for the process pool *after* planning: the pool starts with the run, so
the part of its start-up that overlapped planning costs nothing and is not counted twice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from superflow.pipeline.dag.task import TaskReport


@dataclass(frozen=True)
class RunTiming:
    """Time stamps of one run (seconds since the epoch); `pool_ready_at` is None without a local
    process pool, the task stamps None when no task ran."""

    started_at: float
    planned_at: float
    pool_ready_at: float | None
    first_task_at: float | None
    last_task_at: float | None
    finished_at: float

    @property
    def wall_s(self) -> float:
        return self.finished_at - self.started_at

    @property
    def planning_s(self) -> float:
        return self.planned_at - self.started_at

    @property
    def workers_s(self) -> float:
        """Waiting for the first worker process after the plan was ready."""
        return max(0.0, self.pool_ready_at - self.planned_at) if self.pool_ready_at is not None else 0.0

    @property
    def startup_s(self) -> float:
        """Run start to the first task's start: the fixed cost before any work (the whole run when no task ran)."""
        return (self.first_task_at if self.first_task_at is not None else self.finished_at) - self.started_at

    @property
    def dispatch_s(self) -> float:
        """The rest of the start-up: building the dask graph, sending the first task, a worker
        importing what the preloaded modules did not cover."""
        return max(0.0, self.startup_s - self.planning_s - self.workers_s)

    @property
    def work_s(self) -> float:
        """First task start to last task end."""
        if self.first_task_at is None or self.last_task_at is None:
            return 0.0
        return self.last_task_at - self.first_task_at

    @property
    def wrapup_s(self) -> float:
        """Last task end to the end of the run: closing the pool, reading sidecars, the manifest."""
        return self.finished_at - (self.last_task_at if self.last_task_at is not None else self.finished_at)

    def format(self) -> str:
        if self.first_task_at is None:
            return f"no task to run: planning {self.planning_s:.2f} s; wrap-up {self.wall_s - self.planning_s:.2f} s"
        workers = f"workers {self.workers_s:.2f} s, " if self.pool_ready_at is not None else ""
        return (
            f"start-up {self.startup_s:.2f} s before the first task (planning {self.planning_s:.2f} s, {workers}"
            f"dispatch {self.dispatch_s:.2f} s); work {self.work_s:.2f} s; wrap-up {self.wrapup_s:.2f} s"
        )


def run_timing(*, started_at: float, planned_at: float, pool_ready_at: float | None, reports: Sequence[TaskReport], finished_at: float) -> RunTiming:
    """The RunTiming of a run whose tasks returned `reports`."""
    return RunTiming(
        started_at=started_at,
        planned_at=planned_at,
        pool_ready_at=pool_ready_at,
        first_task_at=min((r.started_at for r in reports), default=None),
        last_task_at=max((r.finished_at for r in reports), default=None),
        finished_at=finished_at,
    )
