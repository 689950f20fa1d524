"""No process outlives a driver killed by SIGKILL (issue 20.7): the forkserver, its workers and the
resource tracker all end within seconds, though the driver ran no clean-up at all."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from superflow.schemas.lock import process_alive, process_start

SCRIPT = Path(__file__).with_name("dag_resume_script.py")


def children() -> dict[int, int]:
    """pid -> parent pid of every process of this host that /proc shows."""
    table = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                table[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[-1].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    return table


def descendants(root: int) -> set[int]:
    table = children()
    found, todo = set(), [root]
    while todo:
        parent = todo.pop()
        for pid, ppid in table.items():
            if ppid == parent and pid not in found:
                found.add(pid)
                todo.append(pid)
    return found


def test_sigkill_of_the_driver_alone_leaves_no_process_behind(tmp_path: Path) -> None:
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, str(SCRIPT), str(out), "processes", "2.0"], start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "stages").glob("*/*.json")) and time.monotonic() < deadline:  # workers busy
            assert driver.poll() is None, "the run ended before it could be killed"
            time.sleep(0.1)
        left = {pid: process_start(pid) for pid in descendants(driver.pid)}
        # The resource tracker, the forkserver and at least one worker forked from it.
        assert len(left) >= 3, left
        driver.send_signal(signal.SIGKILL)  # the driver alone, not its process group
        driver.wait()
        deadline = time.monotonic() + 15
        while any(process_alive(pid, start) for pid, start in left.items()) and time.monotonic() < deadline:
            time.sleep(0.2)
        alive = [pid for pid, start in left.items() if process_alive(pid, start)]
        assert alive == [], f"still running 15 s after the driver's SIGKILL: {alive}"
    finally:
        if driver.poll() is None:
            driver.kill()
        try:
            os.killpg(driver.pid, signal.SIGKILL)  # whatever a failed run left, so that no test leaks it
        except ProcessLookupError:
            pass
