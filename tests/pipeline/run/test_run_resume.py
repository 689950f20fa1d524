"""Kill -9 a real `superflow-pipeline run` (process scheduler) partway; running it again finishes the
job without redoing finished stages, and the result equals an uninterrupted run's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from superflow.pipeline.tools.validate import validate_output
from tests.pipeline.run_helpers import actions, assert_same_output, baseline_output, cli_args, run_sync

START_TIMEOUT_S = 120  # the child imports torch and spawns a worker that does too, on shared CPUs


def cli_command() -> list[str]:
    script = Path(sys.executable).with_name("superflow-pipeline")
    if script.is_file():
        return [str(script)]
    return [sys.executable, "-c", "from superflow.cli import pipeline_main; pipeline_main()"]


def kill_after_first_stage(args: list[str], out: Path) -> set[str]:
    """Start the CLI in its own process group, SIGKILL the group once a stage sidecar exists; return
    the stages whose sidecars were there after the kill."""
    proc = subprocess.Popen([*cli_command(), "--log-level", "WARNING", *args], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not list((out / "work" / "stages").glob("*/*.json")):
            if proc.poll() is not None or time.monotonic() > deadline:
                stderr = proc.stderr.read().decode(errors="replace") if proc.poll() is not None and proc.stderr else ""
                pytest.fail(f"the run ended (rc={proc.returncode}) or stalled before it could be killed\n{stderr}")
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its pool workers: the group we started
        proc.wait(timeout=30)
        if proc.stderr:
            proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    time.sleep(0.2)  # let any orphaned worker notice its parent is gone before we look
    return {p.parent.name for p in (out / "work" / "stages").glob("*/*.json")}


@pytest.mark.slow
def test_killed_run_resumes_to_the_uninterrupted_output(tmp_path_factory: pytest.TempPathFactory, tiny_world,
                                                         tmp_path: Path) -> None:
    out = tmp_path / "out"
    finished = kill_after_first_stage(cli_args(tiny_world, out, "--workers", "1", scheduler="processes"), out)
    assert finished and "write" not in finished, "the kill must land partway through the run"
    assert not (out / "frames.parquet").exists()

    result = run_sync(tiny_world, out)

    assert result.summary.ok and result.frames_written
    done = actions(result.summary)
    assert finished == {s for s, a in done.items() if a == "current"}, (finished, done)
    assert not [p for p in (out / "work").rglob(".*") if p.is_file()], "temporaries left behind"
    assert validate_output(out).ok
    assert_same_output(baseline_output(tmp_path_factory, tiny_world), out)
