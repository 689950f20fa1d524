"""Run units in worker processes: ``concurrent.futures.ProcessPoolExecutor``, ``jobs`` at a time.

Every unit gets a fresh ``spawn``-ed process (``max_tasks_per_child=1``): its peak RSS is its own
(`cell.peak_memory`), no torch or CUDA state leaks from one unit into the next, and ``--jobs 1`` runs
exactly the code ``--jobs 2`` runs. Each worker uses ``threads`` torch threads (default 1), so results
do not depend on how many jobs share the machine. A failed unit is logged and reported at the end; the
others go on.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from superflow.trainer.ablate.cell import UnitOutcome, run_unit
from superflow.trainer.ablate.plan import UnitSpec

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSummary:
    """The outcome of every unit that ran, and the error of every one that failed."""

    outcomes: tuple[UnitOutcome, ...]
    failures: dict[str, str]


def _init_worker(threads: int, log_level: int) -> None:
    """Before any unit: one BLAS / torch thread count and the parent's log level."""
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = str(threads)
    import torch

    torch.set_num_threads(threads)
    logging.basicConfig(level=log_level, format="%(asctime)s %(levelname)s [%(processName)s] %(name)s: %(message)s")


def run_units(units: list[UnitSpec], *, jobs: int, threads: int) -> RunSummary:
    """Run ``units`` with ``jobs`` worker processes; returns what each did or why it failed."""
    if not units:
        return RunSummary((), {})
    level = logging.getLogger().getEffectiveLevel()
    outcomes: list[UnitOutcome] = []
    failures: dict[str, str] = {}
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_init_worker,
                             initargs=(threads, level), max_tasks_per_child=1) as pool:
        futures: dict[Future[UnitOutcome], UnitSpec] = {pool.submit(run_unit, unit): unit for unit in units}
        for future in as_completed(futures):
            unit = futures[future]
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 (one failed unit must not stop the others)
                failures[unit.key] = f"{type(exc).__name__}: {exc}"
                logger.error("ablation unit %s failed: %s", unit.key, failures[unit.key])
                continue
            outcomes.append(outcome)
            logger.info("ablation unit %s: ran %s, finished before %s (%.0f s)", outcome.key,
                        list(outcome.ran) or "nothing", list(outcome.finished_before) or "none", outcome.seconds)
    return RunSummary(tuple(outcomes), failures)
