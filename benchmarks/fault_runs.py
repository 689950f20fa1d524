"""How `faults.py` runs the CLIs and reads what they left: each command in its own session (so that a
kill reaches its workers and what outlives it can be found), under a time limit that proves it does
not hang; the processes of its session still alive after it ended; a shard folder's sample fates; two
output folders compared array by array.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import zarr

CLIS = {"pipeline": "import sys; from superflow.cli import pipeline_main; sys.exit(pipeline_main())",
        "train": "import sys; from superflow.trainer.cli import main; sys.exit(main())"}
FAST = ("features.teacher.input_size=[56,112]",)
HANG_S = 600.0  # a run of these tiny worlds that takes longer than this is taken to hang
LINGER_S = 15.0  # how long a run's processes may take to end after it did


@dataclass(frozen=True)
class Ran:
    """One command's end: `code` None when it was killed (by the caller's `kill_after`, or for hanging)."""

    code: int | None
    hung: bool
    stderr: str
    left: int  # processes of its session alive LINGER_S after it ended (then killed)
    pid: int


def session_pids(sid: int) -> set[int]:
    """The live (not zombie) processes of session `sid`, from /proc."""
    found = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[-1].split()
        except OSError:
            continue
        if len(fields) > 3 and fields[0] != "Z" and int(fields[3]) == sid:
            found.add(int(entry.name))
    return found


def reap_session(sid: int, linger: float = LINGER_S) -> int:
    """Wait up to `linger` s for session `sid` to be empty; SIGKILL what is left and count it."""
    deadline = time.monotonic() + linger
    while (left := session_pids(sid)) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return len(left)


def start(cli: str, args: list[str], log: Path) -> subprocess.Popen:
    """`cli` ("pipeline" or "train") with `args`, in a new session, stderr to `log`."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as err:
        return subprocess.Popen([sys.executable, "-c", CLIS[cli], *args], stdout=subprocess.DEVNULL, stderr=err,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def finish(proc: subprocess.Popen, log: Path, kill_after: float | None = None, limit: float = HANG_S) -> Ran:
    """Wait for `proc` (SIGKILL its process group after `kill_after` s, or after `limit` s: a hang)."""
    try:
        code: int | None = proc.wait(timeout=kill_after if kill_after is not None else limit)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        code = None
    left = reap_session(proc.pid)
    return Ran(code, code is None and kill_after is None, log.read_text(errors="replace"), left, proc.pid)


def pipeline_args(world: Path, out: Path, version: str, *overrides: str, scheduler: str = "sync",
                  log_level: str = "ERROR", command: str = "run", extra: tuple[str, ...] = ()) -> list[str]:
    """The arguments of `superflow-pipeline run` (or `scans`, which takes no overrides) on a soak world."""
    common = ["--log-level", log_level, command, "--dataroot", str(world), "--version", version, "--out", str(out)]
    if command == "scans":
        return [*common, "--dataset", "nuscenes"]
    return [*common, "--scheduler", scheduler, "--workers", "2", "--no-progress", *extra, *FAST, *overrides]


def run_pipeline(world: Path, out: Path, version: str, *overrides: str, kill_after: float | None = None,
                 **options: object) -> Ran:
    """One pipeline command to its end (or killed after `kill_after` s); its stderr in OUT's sibling log."""
    log = out.parent / f"{out.name}.stderr.log"
    ran = finish(start("pipeline", pipeline_args(world, out, version, *overrides, **options), log), log, kill_after)
    if kill_after is None and (ran.code not in (0, 1) or "Traceback" in ran.stderr):
        print(f"  run ended with {ran.code}: {ran.stderr[-2000:]}", file=sys.stderr)
    return ran


def sample_fates(out: Path) -> dict[str, str]:
    """Sample token -> its frames.parquet status ("missing" when a written row's group lacks it)."""
    if not (out / "frames.parquet").is_file():
        return {}
    fates = {}
    for row in pq.read_table(out / "frames.parquet").to_pylist():
        status = row["status"]
        if status == "ok":
            group = out / row["shard"]
            tokens = zarr.open_group(group, mode="r").attrs["sample_tokens"] if group.is_dir() else []
            if row["index_in_shard"] >= len(tokens) or tokens[row["index_in_shard"]] != row["sample_token"]:
                status = "missing"
        fates[row["sample_token"]] = status
    return fates


def groups_of(out: Path) -> list[Path]:
    """The groups a run writes in `out` (shards/shard-*.zarr or scans/scan-*.zarr), not a user's."""
    return sorted([*(out / "shards").glob("shard-*.zarr"), *(out / "scans").glob("scan-*.zarr")])


def same_output(a: Path, b: Path) -> tuple[int, int]:
    """(groups of `a` equal to `b`'s, groups in `a`), comparing every array and the attributes, and
    frames.parquet (0 equal when it differs, or when the two hold other groups)."""
    groups = groups_of(a)
    names = [p.relative_to(a) for p in groups]
    if not (a / "frames.parquet").is_file() or names != [p.relative_to(b) for p in groups_of(b)] or \
            not pq.read_table(a / "frames.parquet").equals(pq.read_table(b / "frames.parquet")):
        return 0, len(groups)
    equal = 0
    for name in names:
        ga, gb = zarr.open_group(a / name, mode="r"), zarr.open_group(b / name, mode="r")
        same = ga.attrs.asdict() == gb.attrs.asdict() and _array_keys(ga) == _array_keys(gb)
        equal += same and all(np.array_equal(ga[k][...], gb[k][...]) for k in _array_keys(ga))
    return equal, len(groups)


def all_equal(a: Path, b: Path) -> bool:
    equal, total = same_output(a, b)
    return total > 0 and equal == total


def _array_keys(group: zarr.Group, prefix: str = "") -> list[str]:
    keys = [prefix + name for name, _ in group.arrays()]
    for name, sub in group.groups():
        keys += _array_keys(sub, f"{prefix}{name}/")
    return sorted(keys)


def listing(root: Path, skip: tuple[str, ...] = (".lock",)) -> dict[str, str]:
    """Every file or link under `root` but those starting with a `skip` prefix -> its content's digest
    (a link's target): to prove nothing changed (a file rewritten with the same bytes is unchanged)."""
    found = {}
    for path in sorted(root.rglob("*")):
        name = str(path.relative_to(root))
        if name.startswith(skip) or (path.is_dir() and not path.is_symlink()):
            continue
        found[name] = f"-> {os.readlink(path)}" if path.is_symlink() else hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def error_line(stderr: str) -> str:
    """The CLI's one-line refusal ('Error: ...', printed last), or '' when there is none."""
    return next((line for line in reversed(stderr.splitlines()) if line.startswith("Error:")), "")
