"""One writer at a time on an output folder (issue 12, items 4 and 7): a second run is refused naming the
owner, a killed run's lock is taken over, the lock is released on errors, and the temporaries a killed
run left are removed at the next run's start, only by the run that holds the lock."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from superflow.pipeline.run import preprocess as run_module
from superflow.pipeline.base.errors import StageError
from tests.pipeline.run_helpers import assert_same_output, baseline_output, cli_args, copy_output, invoke, run_sync

# A second process that takes OUT/.lock through the library and holds it until killed.
HOLDER = """
import sys, time
from superflow.pipeline.dag.lock import output_lock
with output_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(600)
"""


@pytest.fixture()
def holder(tmp_path: Path) -> Iterator[tuple[subprocess.Popen, Path]]:
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
        yield proc, out
    finally:
        proc.kill()
        proc.wait()


def test_a_second_run_is_refused_naming_the_owner(holder: tuple[subprocess.Popen, Path], tiny_world) -> None:
    proc, out = holder
    leftover = out / "shards" / ".shard-00000.zarr.tmp-0123456789ab"
    leftover.mkdir(parents=True)  # the holder may be writing it: the refused run must not touch it
    result = invoke(cli_args(tiny_world, out))
    assert result.exit_code != 0
    assert f"pid {proc.pid} on host {socket.gethostname()}" in result.output, result.output
    assert "another run is writing to" in result.output and "Traceback" not in result.output
    assert not (out / "config.yaml").exists()  # the refused run wrote nothing
    assert leftover.is_dir() and (out / ".lock").is_file()


def test_the_lock_of_a_killed_run_is_taken_over(holder: tuple[subprocess.Popen, Path], tiny_world,
                                                tmp_path_factory: pytest.TempPathFactory) -> None:
    proc, out = holder
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert (out / ".lock").is_file()  # a SIGKILL cannot release it
    result = run_sync(tiny_world, out)
    assert result.summary.ok and result.frames_written
    assert not (out / ".lock").exists()
    assert_same_output(out, baseline_output(tmp_path_factory, tiny_world))


def test_the_lock_is_held_during_the_run_and_released_on_error(tiny_world, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    seen: list[str] = []

    def failing_run(*args: object, **kwargs: object) -> None:
        seen.append((out / ".lock").read_text())
        raise StageError("boom")

    monkeypatch.setattr(run_module, "run_pipeline", failing_run)
    with pytest.raises(StageError, match="boom"):
        run_sync(tiny_world, out)
    assert len(seen) == 1 and f'"pid": {os.getpid()}' in seen[0]
    assert not (out / ".lock").exists()


def test_temporaries_of_a_killed_run_are_removed_at_start(tiny_world, tmp_path: Path,
                                                          tmp_path_factory: pytest.TempPathFactory) -> None:
    baseline = baseline_output(tmp_path_factory, tiny_world)
    out = copy_output(baseline, tmp_path / "out")
    shard_tmp = out / "shards" / ".shard-00000.zarr.tmp-0123456789ab"
    (shard_tmp / "points").mkdir(parents=True)
    (shard_tmp / "points" / "zarr.json").write_text("{}")
    old_tmp = out / "shards" / ".shard-00000.zarr.tmp-0123456789ab-old"
    old_tmp.mkdir()
    frames_tmp = out / ".frames.parquet.tmp-0123456789ab"
    frames_tmp.write_bytes(b"partial")
    result = run_sync(tiny_world, out)
    assert result.summary.ok
    assert not shard_tmp.exists() and not old_tmp.exists() and not frames_tmp.exists()
    assert sorted(p.name for p in (out / "shards").iterdir()) == sorted(p.name for p in (baseline / "shards").iterdir())
    assert_same_output(out, baseline)
