"""The output-folder lock's takeover rules: a dead or reused pid on this host, or a garbled file, is stale;
a live owner or one on another host is not (the two-process tests are in tests/pipeline/run/test_run_lock.py)."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import pytest

from superflow.pipeline.dag.lock import LOCK_FILE, acquire_lock, output_lock, release_lock
from superflow.pipeline.base.errors import OutputLockedError


def write_lock(folder: Path, **fields: object) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    owner = {"pid": os.getpid(), "host": socket.gethostname(), "started_at": 0.0, "proc_start": "", "command": "x"}
    owner.update(fields)
    path = folder / LOCK_FILE
    path.write_text(json.dumps(owner))
    return path


def test_a_live_owner_is_refused_and_the_lock_kept(tmp_path: Path) -> None:
    with output_lock(tmp_path) as owner:
        with pytest.raises(OutputLockedError, match=f"pid {owner.pid} on host {owner.host}"):
            acquire_lock(tmp_path)
        assert (tmp_path / LOCK_FILE).is_file()
    assert not (tmp_path / LOCK_FILE).exists()


def test_another_hosts_lock_is_never_taken_over(tmp_path: Path) -> None:
    path = write_lock(tmp_path, host="elsewhere.example", pid=1)
    with pytest.raises(OutputLockedError, match=f"host elsewhere.example.*delete {path}"):
        acquire_lock(tmp_path)


@pytest.mark.parametrize("fields", [{"proc_start": "1"}, {"pid": 2**22 + 12345}], ids=["reused_pid", "dead_pid"])
def test_a_stale_lock_is_taken_over(tmp_path: Path, fields: dict[str, object]) -> None:
    write_lock(tmp_path, **fields)
    owner = acquire_lock(tmp_path)
    assert json.loads((tmp_path / LOCK_FILE).read_text())["proc_start"] == owner.proc_start
    release_lock(tmp_path, owner)
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_garbled_lock_is_taken_over(tmp_path: Path) -> None:
    (tmp_path / LOCK_FILE).write_text("{not json")
    owner = acquire_lock(tmp_path)
    assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == owner.pid == os.getpid()


def test_release_leaves_another_owners_lock(tmp_path: Path) -> None:
    owner = acquire_lock(tmp_path)
    write_lock(tmp_path, pid=1, host="elsewhere.example")  # replaced behind our back
    release_lock(tmp_path, owner)
    assert (tmp_path / LOCK_FILE).is_file()
