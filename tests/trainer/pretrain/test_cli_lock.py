"""One writer per run folder in `superflow-train` (issue 20.1): every command that writes a run folder
takes the pipeline's lock on it (`superflow.schemas.lock`), so a second run on one --out is refused
naming the first, and the lock of a killed run is taken over."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from superflow.trainer.cli import main
from tests.trainer.pretrain.pretrain_helpers import tiny_args

# A second process that takes FOLDER/.lock through the shared lock and holds it until killed.
HOLDER = """
import sys, time
from superflow.schemas.lock import output_lock
with output_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(600)
"""


def invoke(*args: str) -> Result:
    return CliRunner().invoke(main, ["--log-level", "WARNING", *args], catch_exceptions=False)


@pytest.fixture()
def holder(tmp_path: Path) -> Iterator[tuple[subprocess.Popen, Path]]:
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
        yield proc, run
    finally:
        proc.kill()
        proc.wait()


def _commands(run: Path, data: Path) -> dict[str, list[str]]:
    """Each command that writes a run folder, writing `run` (the lock is taken before any data is read)."""
    train = ["--data", str(data), "--out", str(run), "--init", "random"]
    return {
        "pretrain": ["pretrain", "--data", str(data), "--out", str(run)],
        "linear-probe": ["linear-probe", *train],
        "finetune": ["finetune", *train],
        "semi": ["semi", *train],
        "evaluate": ["evaluate", "--data", str(data), "--model", str(run)],
        "report": ["report", "--runs", str(data), "--out", str(run)],
        "demo": ["demo", "--data", str(data), "--workdir", str(run)],
    }


@pytest.mark.parametrize("command", ["pretrain", "linear-probe", "finetune", "semi", "evaluate", "report", "demo"])
def test_every_run_folder_command_refuses_a_folder_another_run_writes(holder: tuple[subprocess.Popen, Path],
                                                                       tmp_path: Path, command: str) -> None:
    proc, run = holder
    data = tmp_path / "data"
    data.mkdir()
    result = invoke(*_commands(run, data)[command])
    assert result.exit_code != 0
    assert f"another run is writing to {run}: pid {proc.pid} on host {socket.gethostname()}" in result.output, result.output
    assert "Traceback" not in result.output
    assert (run / ".lock").is_file() and sorted(p.name for p in run.iterdir()) == [".lock"]  # nothing written


def test_the_lock_of_a_killed_pretraining_is_taken_over(holder: tuple[subprocess.Popen, Path],
                                                        semantic_data: Path) -> None:
    proc, run = holder
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (run / ".lock").is_file()  # a SIGKILL cannot release it
    result = invoke("pretrain", "--data", str(semantic_data), "--out", str(run), *tiny_args("run.max_steps=1"))
    assert result.exit_code == 0, result.output
    assert (run / "backbone.pt").is_file() and not (run / ".lock").exists()


def test_the_lock_is_released_when_the_command_fails(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = invoke("pretrain", "--data", str(tmp_path / "no-data"), "--out", str(run))
    assert result.exit_code != 0 and "Traceback" not in result.output
    assert not (run / ".lock").exists()


def test_a_bogus_log_level_is_one_line() -> None:
    result = CliRunner().invoke(main, ["--log-level", "BOGUS", "pretrain", "--help"])
    assert result.exit_code == 2 and "Invalid value for '--log-level'" in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
