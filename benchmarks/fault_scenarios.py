"""The output-folder and process faults `faults.py` injects, one scenario each (issue 20): a deleted group
or work-store entry, a user's folder or link under OUT/shards, a layout switch on one OUT, a SIGKILL of
the pipeline's driver alone, two `superflow-train pretrain` runs on one --out at once.

Each scenario copies the clean run's output (or starts a fresh one), does its damage, runs the CLI as a
user would, checks the outcome it must have (the fault's "reason"), repairs where a repair is the
user's to make, and compares the result with the clean run's: an `Outcome`.
"""

from __future__ import annotations

import csv
import os
import random
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from fault_runs import (HANG_S, all_equal, finish, groups_of, listing, pipeline_args, reap_session, run_pipeline,
                        sample_fates, session_pids, start)


@dataclass(frozen=True)
class Outcome:
    kind: str
    caught: bool  # the fault had the outcome it must have (refused, rebuilt, left alone: see each kind)
    lost: int  # samples ok in the clean run and not ok at the end
    equal: bool  # the output after the repair equals the clean run's
    left: int  # processes of the scenario's runs alive after they ended
    note: str = ""


@dataclass
class Soak:
    """What every scenario starts from: the clean world and its clean output, and a scratch folder."""

    world: Path
    out: Path
    version: str
    work: Path
    rng: random.Random
    made: dict[str, Path] = field(default_factory=dict)  # other clean outputs, each made when first needed

    def fresh(self, name: str, source: Path | None = None) -> Path:
        """An empty scratch folder `name`, holding a copy of `source` as `out` when given."""
        folder = self.work / name
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        if source is not None:
            shutil.copytree(source, folder / "out", symlinks=True)
        return folder

    def clean(self, name: str, *overrides: str) -> Path:
        """The clean output of the world with `overrides` (made once, on first use)."""
        if name not in self.made:
            out = self.fresh(f"clean-{name}") / "out"
            ran = run_pipeline(self.world, out, self.version, *overrides)
            if ran.code != 0:
                raise RuntimeError(f"the clean {name} run failed ({ran.code}): {ran.stderr[-2000:]}")
            self.made[name] = out
        return self.made[name]


def lost(out: Path, clean: Path) -> int:
    fates = sample_fates(out)
    return sum(fates.get(token) != "ok" for token, fate in sample_fates(clean).items() if fate == "ok")


def work_files(out: Path) -> set[str]:
    return {str(p.relative_to(out)) for p in (out / "work").rglob("*") if p.is_file()}


def deleted_output(soak: Soak, kind: str) -> Outcome:
    """A group, or one work-store file, deleted: a plain re-run rebuilds it (every file a clean run
    leaves is there again) and the output equals the clean run's."""
    out = soak.fresh(kind, soak.out) / "out"
    if kind == "deleted_shard":
        target = soak.rng.choice(groups_of(out))
        shutil.rmtree(target)
    else:
        target = soak.rng.choice(sorted(p for p in (out / "work" / "stages").glob("*/*") if p.is_file()))
        target.unlink()
    ran = run_pipeline(soak.world, out, soak.version)
    rebuilt = ran.code == 0 and target.exists() and work_files(out) == work_files(soak.out)
    return Outcome(kind, rebuilt, lost(out, soak.out), all_equal(out, soak.out), ran.left, str(target.relative_to(out)))


def foreign_entry(soak: Soak, kind: str) -> Outcome:
    """A user's folder, or a link to one outside OUT, under OUT/shards: a plain re-run leaves it (and
    what a link points to) alone and says so at WARNING; the rest equals the clean run's."""
    folder = soak.fresh(kind, soak.out)
    out = folder / "out"
    if kind == "foreign_folder":
        entry = out / "shards" / soak.rng.choice(("mine.zarr", "shard-00099.zarr"))
        entry.mkdir()
    else:
        (folder / "outside" / "precious.zarr").mkdir(parents=True)
        entry = out / "shards" / soak.rng.choice(("link.zarr", "shard-00098.zarr"))
        entry.symlink_to(folder / "outside" / "precious.zarr")
    (entry / "notes.txt").write_text("mine")
    ran = run_pipeline(soak.world, out, soak.version, log_level="WARNING")
    kept = (entry / "notes.txt").is_file() and entry.is_symlink() == (kind == "foreign_link")
    warned = any("WARNING" in line and f"leaving {entry} alone" in line for line in ran.stderr.splitlines())
    if entry.is_symlink():  # the user's entry taken away again, so that the rest can be compared
        entry.unlink()
    else:
        shutil.rmtree(entry, ignore_errors=True)
    return Outcome(kind, ran.code == 0 and kept and warned, lost(out, soak.out), all_equal(out, soak.out), ran.left,
                   f"{entry.name}: kept {kept}, warned {warned}")


SCANS = ("output.layout=scans",)


def layout_switch(soak: Soak, kind: str) -> Outcome:
    """The other layout asked of one OUT (`scans` on a shards folder; `run --stage features --force` on
    a scans folder): refused naming the command that updates the folder, nothing there changed; the
    right command afterwards leaves it equal to its clean output."""
    on_scans = kind == "layout_shards_on_scans"
    clean = soak.clean("scans", *SCANS) if on_scans else soak.out
    out = soak.fresh(kind, clean) / "out"
    before = listing(out)
    if on_scans:
        ran = run_pipeline(soak.world, out, soak.version, log_level="WARNING", extra=("--stage", "features", "--force"))
        says = ("holds the scans layout", "To update the scans output, run superflow-pipeline scans")
    else:
        ran = run_pipeline(soak.world, out, soak.version, log_level="WARNING", command="scans")
        says = ("holds the shards layout", "run superflow-pipeline run ... output.layout=shards")
    refused = ran.code == 1 and all(s in ran.stderr for s in says) and "Traceback" not in ran.stderr
    unchanged = listing(out) == before
    again = run_pipeline(soak.world, out, soak.version, *(SCANS if on_scans else ()))
    return Outcome(kind, refused and unchanged, lost(out, clean), again.code == 0 and all_equal(out, clean),
                   ran.left + again.left, f"refused {refused}, nothing changed {unchanged}")


# The stages after whose first finished task a driver is killed (the last ones may end with the run).
KILL_AFTER_STAGES = ("calibrate", "superpixels", "project", "unify", "features")


def wait_for(paths: Callable[[], list[Path]], proc: subprocess.Popen) -> None:
    """Until `paths()` finds something, or `proc` ended, or HANG_S passed."""
    deadline = time.monotonic() + HANG_S
    while not paths() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)


def driver_sigkill(soak: Soak, kind: str) -> Outcome:
    """SIGKILL of the driver alone (not its process group) of a run with worker processes, once a task of
    a random stage finished: every process it started ends by itself within seconds; a plain re-run
    equals the clean run."""
    out = soak.fresh(kind) / "out"
    log = out.parent / "killed.stderr.log"
    proc = start("pipeline", pipeline_args(soak.world, out, soak.version, scheduler="processes"), log)
    stage = soak.rng.choice(KILL_AFTER_STAGES)
    wait_for(lambda: list((out / "work" / "stages" / stage).glob("*.json")), proc)
    started = session_pids(proc.pid) - {proc.pid}  # the forkserver, its workers, the resource tracker
    running = proc.poll() is None
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    left = reap_session(proc.pid)
    ran = run_pipeline(soak.world, out, soak.version)
    caught = running and len(started) >= 2 and left == 0 and ran.code == 0
    return Outcome(kind, caught, lost(out, soak.out), all_equal(out, soak.out), left + ran.left,
                   f"killed after a {stage} task, {len(started)} processes under it"
                   f"{'' if running else ' (it had ended)'}")


# The pretraining tests' tiny trainer (tests/trainer/pretrain/pretrain_helpers.TINY), a few steps.
TRAIN_TINY = ("model.backbone=minkunet18", "model.width_scale=0.125", "model.embed_dim=16", "data.batch_size=2",
              "data.num_workers=0", "data.shuffle_buffer=4", "run.progress=false", "run.log_every=1", "run.max_steps=4")
LOSS_COLUMNS = ("step", "epoch", "lr", "loss_total")


def pretrain(soak: Soak, run: Path, log: Path) -> subprocess.Popen:
    """One tiny `superflow-train pretrain` on the clean shards into `run`, started (not waited for)."""
    return start("train", ["--log-level", "WARNING", "pretrain", "--data", str(soak.out), "--out", str(run),
                           *TRAIN_TINY], log)


def metrics(run: Path) -> list[tuple[str, ...]]:
    if not (run / "metrics.csv").is_file():
        return []
    with (run / "metrics.csv").open(newline="") as file:
        return [tuple(row[c] for c in LOSS_COLUMNS) for row in csv.DictReader(file)]


def solo_metrics(soak: Soak) -> list[tuple[str, ...]]:
    """metrics.csv of one pretraining alone on the clean shards (made once)."""
    if "train" not in soak.made:
        folder = soak.fresh("clean-train")
        ran = finish(pretrain(soak, folder / "run", folder / "stderr.log"), folder / "stderr.log")
        if ran.code != 0:
            raise RuntimeError(f"the clean pretraining failed ({ran.code}): {ran.stderr[-2000:]}")
        soak.made["train"] = folder / "run"
    return metrics(soak.made["train"])


def concurrent_pretrain(soak: Soak, kind: str) -> Outcome:
    """Two `superflow-train pretrain` on one --out started at once: exactly one runs, the other refuses
    naming the lock's owner and writes nothing; metrics.csv is the solo run's, step by step."""
    solo = solo_metrics(soak)
    folder = soak.fresh(kind)
    run = folder / "run"
    together = soak.rng.random() < 0.5  # else the second starts once the first has logged a step
    procs = [pretrain(soak, run, folder / "a.stderr.log")]
    if not together:
        wait_for(lambda: [p for p in [run / "metrics.csv"] if p.is_file() and p.stat().st_size > 100], procs[0])
    procs.append(pretrain(soak, run, folder / "b.stderr.log"))
    ends = [finish(proc, folder / f"{name}.stderr.log") for proc, name in zip(procs, "ab")]
    won = [r for r in ends if r.code == 0]
    refused = [r for r in ends if r.code not in (0, None) and "Traceback" not in r.stderr]
    caught = len(won) == 1 and len(refused) == 1 and \
        f"another run is writing to {run}: pid {won[0].pid}" in refused[0].stderr
    rows = metrics(run)
    steps = [int(row[0]) for row in rows]
    return Outcome(kind, caught, 0, rows == solo and (run / "backbone.pt").is_file(), sum(r.left for r in ends),
                   f"{'started together' if together else 'b started mid-run'}: exit codes "
                   f"{[r.code for r in ends]}, steps {steps}")


SCENARIOS: dict[str, Callable[[Soak, str], Outcome]] = {
    "deleted_shard": deleted_output,
    "deleted_work_entry": deleted_output,
    "foreign_folder": foreign_entry,
    "foreign_link": foreign_entry,
    "layout_scans_on_shards": layout_switch,
    "layout_shards_on_scans": layout_switch,
    "driver_sigkill": driver_sigkill,
    "concurrent_pretrain": concurrent_pretrain,
}
