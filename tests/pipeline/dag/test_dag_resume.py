"""Resumability for real: SIGKILL a run partway, run it again, compare with an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dag_resume_script import RESUME_CONFIG, RESUME_UNITS
from dag_toy_stages import CALLS_ENV, DATASET, toy_graph
from superflow.pipeline.dag import ArtifactStore, RunOptions, run_pipeline

SCRIPT = Path(__file__).with_name("dag_resume_script.py")
N_TASKS = 18


def sidecars(out: Path) -> dict[str, str]:
    return {f"{p.parent.name}/{p.stem}": p.read_text() for p in sorted((out / "stages").glob("*/*.json"))}


def data_files(out: Path) -> dict[str, bytes]:
    return {f"{p.parent.name}/{p.name}": p.read_bytes() for p in sorted((out / "stages").glob("*/*.npz"))}


def run_in_process(out: Path, calls: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CALLS_ENV, str(calls))
    summary = run_pipeline(
        toy_graph(),
        RESUME_UNITS,
        config=RESUME_CONFIG,
        out_dir=out,
        externals={"dataset": DATASET},
        options=RunOptions(scheduler="threads", workers=2, progress=False),
    )
    assert summary.ok


def kill_partway(out: Path, calls: Path) -> None:
    """Start the run in its own process group and SIGKILL the group once some tasks have finished."""
    env = {**os.environ, CALLS_ENV: str(calls)}
    proc = subprocess.Popen([sys.executable, str(SCRIPT), str(out), "processes"], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "stages").glob("*/*.json"))) < 4:
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the run ended (rc={proc.returncode}) or stalled before it could be killed")
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its pool workers: the group we started
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_outputs_without_redoing_finished_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out, calls = tmp_path / "killed", tmp_path / "calls.txt"
    kill_partway(out, calls)
    time.sleep(0.3)  # let orphaned pool workers, if any, notice their parent is gone
    finished = sidecars(out)
    assert 4 <= len(finished) < N_TASKS, "the kill must land partway through the run"
    calls.write_text("")

    run_in_process(out, calls, monkeypatch)

    redone = {"/".join(line.split()) for line in calls.read_text().splitlines()}
    assert not redone & set(finished), "finished (stage, unit) tasks were recomputed"
    assert len(redone) == N_TASKS - len(finished)
    after = sidecars(out)
    assert len(after) == N_TASKS
    assert {k: after[k] for k in finished} == finished  # untouched, timestamps included
    assert not [p for p in (out / "stages").rglob(".*") if p.is_file()], "temporaries left behind"

    fresh = tmp_path / "fresh"
    run_in_process(fresh, tmp_path / "fresh_calls.txt", monkeypatch)
    assert data_files(out) == data_files(fresh)
    store_a, store_b = ArtifactStore(out), ArtifactStore(fresh)
    for key in after:
        stage, unit = key.split("/")
        a, b = store_a.read_sidecar(stage, unit), store_b.read_sidecar(stage, unit)
        assert a is not None and b is not None
        assert (a.fingerprint, a.samples, a.has_data) == (b.fingerprint, b.samples, b.has_data)
    assert (out / "manifest.parquet").read_bytes() == (fresh / "manifest.parquet").read_bytes()
