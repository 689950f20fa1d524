"""One writer at a time on an output folder: `FOLDER/.lock`, holding the owner's pid, host and start time.

The one lock of the project: the pipeline holds it on OUT for a run (`superflow.pipeline.dag.lock`
re-exports it), and `superflow-train` on the run folder of every command that writes one (pretrain,
linear-probe, finetune, semi, evaluate, report, demo).

The lock file is published with `os.link` from a complete temporary file, so it never exists half
written and two runs can never both create it. A lock whose owner ran on this host and is gone (its
pid is not running, or is now another process: the kernel's start time differs) is stale: the next run
takes it over, saying so. A lock held on another host cannot be checked from here; the message names
it and says to delete the file once that run is known to be gone. The lock is released when the `with`
block ends, also on an exception; a SIGKILL leaves it behind, stale, for the next run to take over.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import socket
import sys
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

from superflow.schemas.errors import OutputLockedError

logger = logging.getLogger(__name__)

LOCK_FILE = ".lock"
_ATTEMPTS = 5


@dataclass(frozen=True)
class LockOwner:
    """Who holds a lock. `proc_start` is the kernel's start time of the pid (Linux; "" elsewhere)."""

    pid: int
    host: str
    started_at: float  # unix seconds
    proc_start: str = ""
    command: str = ""

    def describe(self) -> str:
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started_at))
        return f"pid {self.pid} on host {self.host}, started {when}" + (f" ({self.command})" if self.command else "")


def process_start(pid: int) -> str:
    """Field 22 of /proc/PID/stat (start time in clock ticks since boot): tells a reused pid apart
    ("" where there is no /proc, or no such process)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return text.rsplit(")", 1)[-1].split()[19]


def _this_process() -> LockOwner:
    return LockOwner(pid=os.getpid(), host=socket.gethostname(), started_at=time.time(),
                     proc_start=process_start(os.getpid()), command=" ".join(sys.argv)[:300])


def _read_owner(path: Path) -> LockOwner | None:
    """The owner written in `path`; None when the file is gone. An unreadable file reads as a dead owner."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    try:
        raw = json.loads(text)
        return LockOwner(pid=int(raw["pid"]), host=str(raw["host"]), started_at=float(raw["started_at"]),
                         proc_start=str(raw.get("proc_start", "")), command=str(raw.get("command", "")))
    except (ValueError, KeyError, TypeError):
        return LockOwner(pid=-1, host=socket.gethostname(), started_at=0.0)  # garbage: nobody can own it


def process_alive(pid: int, start: str = "") -> bool:
    """Whether process `pid` of this host is running and, when `start` (its `process_start`) is given,
    is still that process and not a later one that reuses the pid. A zombie counts as gone."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # it exists, under another user
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0]
    except (OSError, IndexError):
        state = ""
    now = process_start(pid)
    return state != "Z" and not (start and now and now != start)


def _alive(owner: LockOwner) -> bool:
    """Whether `owner` may still be running. Owners on other hosts are assumed alive."""
    if owner.host != socket.gethostname():
        return True
    return process_alive(owner.pid, owner.proc_start)


def _publish(path: Path, owner: LockOwner) -> bool:
    """Create `path` holding `owner`, atomically; False when it exists already."""
    tmp = path.with_name(f"{path.name}.new-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    tmp.write_text(json.dumps(asdict(owner)), encoding="utf-8")
    try:
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
        return _publish_exclusive(path, owner)  # a filesystem without hard links
    finally:
        tmp.unlink(missing_ok=True)


def _publish_exclusive(path: Path, owner: LockOwner) -> bool:
    # O_EXCL is as exclusive as link; the file is briefly empty, which a reader takes for a dead owner
    # only if it also fails to parse it after the writer's single small write.
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write(json.dumps(asdict(owner)))
    return True


def _remove_stale(path: Path, stale: LockOwner) -> None:
    """Move the stale lock aside and delete it, unless another run replaced it meanwhile."""
    aside = path.with_name(f"{path.name}.stale-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return  # another run removed it first
    if _read_owner(aside) != stale:  # a fresh lock of a run that took over first: put it back
        try:
            os.link(aside, path)
        except FileExistsError:
            pass
    else:
        logger.warning("took over the lock of %s: %s, which is no longer running", path.parent, stale.describe())
    aside.unlink(missing_ok=True)


def acquire_lock(folder: Path) -> LockOwner:
    """Take `folder/.lock` for this process; OutputLockedError naming the owner when another run has it."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    me = _this_process()
    for _ in range(_ATTEMPTS):
        if _publish(path, me):
            _remove_leftovers(path)
            return me
        owner = _read_owner(path)
        if owner is None:
            continue  # released between our two calls
        if _alive(owner):
            raise OutputLockedError(
                f"another run is writing to {folder}: {owner.describe()}. Wait for it to finish (one writer "
                f"at a time per output folder) or use another --out; if that run is gone (another host, or "
                f"a machine that rebooted), delete {path}"
            )
        _remove_stale(path, owner)
    raise OutputLockedError(f"could not take the lock {path} after {_ATTEMPTS} attempts: other runs keep taking it")


def _remove_leftovers(path: Path, min_age_s: float = 60.0) -> None:
    """Delete `.lock.new-*` / `.lock.stale-*` files a process killed while taking a lock left behind
    (old ones only: a young one may belong to a run trying to take the lock right now)."""
    now = time.time()
    for leftover in path.parent.glob(f"{path.name}.*-*"):
        try:
            if now - leftover.stat().st_mtime > min_age_s:
                leftover.unlink()
        except FileNotFoundError:
            pass


def release_lock(folder: Path, owner: LockOwner) -> None:
    """Delete `folder/.lock` if `owner` still holds it."""
    path = folder / LOCK_FILE
    if _read_owner(path) == owner:
        path.unlink(missing_ok=True)


@contextmanager
def output_lock(folder: str | os.PathLike[str]) -> Iterator[LockOwner]:
    """Hold `folder/.lock` for the `with` block (released on any exit but a SIGKILL)."""
    folder = Path(folder)
    owner = acquire_lock(folder)
    try:
        yield owner
    finally:
        release_lock(folder, owner)
