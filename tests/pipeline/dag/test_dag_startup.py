"""The fixed cost of a run is in its summary: start-up (planning, workers, dispatch) before the first
task, work, wrap-up, all from real timestamps, adding up to the wall time; and the process pool's
workers come from a preloaded forkserver with one thread each."""

from __future__ import annotations

import functools
import multiprocessing
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import dag_toy_stages
from dag_toy_stages import CALLS_ENV, DATASET, ToyConfig, toy_graph, toy_units
from superflow.pipeline.dag import ArtifactStore, RunOptions, RunSummary, run_pipeline
from superflow.pipeline.dag.pool import callable_module, pool_modules, start_method, worker_modules
from superflow.pipeline.dag.timing import RunTiming

UNITS = toy_units(n_scenes=1, per_scene=4, max_samples=2)  # 2 units x 3 stages
SLEEP_S = 0.05


def run(out: Path, scheduler: str) -> RunSummary:
    return run_pipeline(toy_graph(), UNITS, config=ToyConfig(sleep_s=SLEEP_S), out_dir=out, externals={"dataset": DATASET},
                        options=RunOptions(scheduler=scheduler, workers=2, progress=False))


def check_adds_up(timing: RunTiming, wall_s: float) -> None:
    parts = (timing.planning_s, timing.workers_s, timing.dispatch_s, timing.work_s, timing.wrapup_s)
    assert all(p >= 0 for p in parts)
    assert timing.wall_s == pytest.approx(wall_s)
    assert 0 <= timing.startup_s <= wall_s
    assert timing.planning_s + timing.workers_s + timing.dispatch_s == pytest.approx(timing.startup_s)
    assert timing.startup_s + timing.work_s + timing.wrapup_s == pytest.approx(wall_s)


@pytest.mark.parametrize("scheduler", ["processes", "sync"])
def test_summary_splits_the_wall_time_into_startup_work_and_wrapup(tmp_path: Path, scheduler: str) -> None:
    summary = run(tmp_path, scheduler)
    timing = summary.timing
    assert timing is not None
    check_adds_up(timing, summary.wall_s)
    sidecars = [ArtifactStore(tmp_path).read_sidecar(s, u.unit_id) for s in ("double", "total", "report") for u in UNITS]
    assert timing.first_task_at == min(s.started_at for s in sidecars if s is not None)
    assert timing.last_task_at == max(s.finished_at for s in sidecars if s is not None)
    assert timing.work_s >= 3 * SLEEP_S  # each unit's three stages run one after the other
    line = summary.format().splitlines()[-1]
    assert line.startswith(f"start-up {timing.startup_s:.2f} s before the first task (planning {timing.planning_s:.2f} s")
    assert f"work {timing.work_s:.2f} s" in line
    if scheduler == "processes":
        assert timing.pool_ready_at is not None and timing.started_at <= timing.pool_ready_at <= timing.first_task_at
        assert f"workers {timing.workers_s:.2f} s" in line
    else:
        assert timing.pool_ready_at is None and timing.workers_s == 0 and "workers" not in line


def test_a_run_with_nothing_to_do_is_all_startup(tmp_path: Path) -> None:
    run(tmp_path, "sync")
    summary = run(tmp_path, "processes")
    timing = summary.timing
    assert timing is not None and timing.first_task_at is None
    assert timing.pool_ready_at is None  # no task, so no worker was waited for
    assert timing.work_s == 0 and timing.wrapup_s == 0
    check_adds_up(timing, summary.wall_s)
    assert summary.format().splitlines()[-1].startswith(f"no task to run: planning {timing.planning_s:.2f} s; wrap-up ")


def test_timing_figures_from_known_stamps() -> None:
    timing = RunTiming(started_at=100.0, planned_at=100.5, pool_ready_at=102.9, first_task_at=103.1, last_task_at=115.1, finished_at=115.4)
    assert (timing.planning_s, timing.workers_s, timing.dispatch_s) == pytest.approx((0.5, 2.4, 0.2))
    assert (timing.startup_s, timing.work_s, timing.wrapup_s, timing.wall_s) == pytest.approx((3.1, 12.0, 0.3, 15.4))
    assert timing.format() == ("start-up 3.10 s before the first task (planning 0.50 s, workers 2.40 s, dispatch 0.20 s); "
                               "work 12.00 s; wrap-up 0.30 s")
    # A pool ready before the plan (its start-up overlapped planning) costs no waiting.
    early = RunTiming(started_at=0.0, planned_at=2.0, pool_ready_at=1.0, first_task_at=2.5, last_task_at=3.0, finished_at=3.0)
    assert early.workers_s == 0 and early.dispatch_s == pytest.approx(0.5)


def test_workers_see_the_environment_the_driver_has_now(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The first run starts the forkserver (if no earlier test did); a variable set after that must
    # still reach the workers forked from it, as it would reach freshly spawned ones.
    run(tmp_path / "first", "processes")
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv(CALLS_ENV, str(calls))
    run(tmp_path / "second", "processes")
    expected = sorted(f"{stage} {u.unit_id}" for stage in ("double", "total", "report") for u in UNITS)
    assert sorted(calls.read_text().splitlines()) == expected


class _Loader:
    def load(self, unit: object) -> None:
        return None


def test_the_workers_preload_the_modules_of_the_stages_and_loaders() -> None:
    assert callable_module(functools.partial(functools.partial(dag_toy_stages.run_total), 1)) == "dag_toy_stages"
    assert callable_module(_Loader().load) == __name__
    assert callable_module(len) is None  # builtins need no import
    assert worker_modules([dag_toy_stages.run_double, dag_toy_stages.run_total, _Loader().load]) == tuple(sorted(("dag_toy_stages", __name__)))
    assert pool_modules(toy_graph().stages, {"dataset": DATASET}) == ("dag_toy_stages",)
    assert start_method() == ("forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn")


def test_an_unguarded_script_gets_a_clear_error_not_a_broken_pool(tmp_path: Path) -> None:
    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from dag_toy_stages import DATASET, ToyConfig, toy_graph, toy_units
        from superflow.pipeline.dag import RunOptions, run_pipeline
        run_pipeline(toy_graph(), toy_units(1, 2, 2), config=ToyConfig(), out_dir={str(tmp_path / "out")!r},
                     externals={{"dataset": DATASET}}, options=RunOptions(progress=False))
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path, check=False)
    assert proc.returncode != 0
    assert "StageError: the worker processes" in proc.stderr and 'if __name__ == "__main__":' in proc.stderr
