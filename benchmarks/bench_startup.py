"""Benchmark: the fixed cost of a small `superflow-pipeline run`, before any work is done.

World: `superflow.synth`, one scene of `--samples` keyframes (default 8: one work unit, so
each of the eight stages is one task), 192x108 images, 180 azimuth steps; generated once into `--world`.

Each pass runs the real command line, `superflow-pipeline run --dataset nuscenes --dataroot W --version
v1.0-trainval --out O --workers 2 --scheduler S`, in a fresh output folder with OMP_NUM_THREADS=1, and
takes its figures from real time stamps: the launch of the process, the INFO log lines the CLI writes
("loaded nuScenes" when the tables are read, "plan:" when the plan is made), the stage sidecars
(`started_at` / `finished_at` of every task), and the end of the process:

    imports+tables  launch -> tables read (interpreter, CLI imports, config, nuScenes tables)
    planning        tables read -> plan made (fingerprints)
    workers         plan made -> first task started (pool start, worker imports, dispatch)
    work            first task started -> last task finished
    exit            last task finished -> process gone (pool shutdown, manifest, interpreter exit)

Medians over `--repeats` passes. The same for the "threads" and "sync" schedulers, which start no
worker process. It also prints the interpreter's bare start and the import time of the modules a
worker needs (`python -X importtime`, cumulative, the heaviest libraries), and the run summary's own
start-up line (present from the commit that added it).

`--python` picks the interpreter (and the `superflow-pipeline` beside it), for another checkout's venv.
Before/after on one checkout: `git checkout BASE -- pipeline/dag/engine.py pipeline/dag/executor.py
pipeline/dag/summary.py`, run, `git checkout HEAD -- ...` (how the figures in the commit were taken). `--prestart` adds a "processes" pass whose driver starts the
workers' forkserver before its own imports (`superflow.pipeline.dag.pool.prestart_workers`).

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_startup.py [--samples 8] [--repeats 3]
        [--schedulers processes,threads,sync] [--python .venv/bin/python] [--prestart] [--world DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HEAVY = ("torch", "cv2", "skimage", "scipy", "onnxruntime", "dask", "distributed", "zarr", "pyarrow", "click")
LOG_STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) \S+ (\S+): (.*)$")
PRESTART = ("from superflow.pipeline.dag.pool import prestart_workers; prestart_workers(['superflow.pipeline.run.graph']); "
            "from superflow.cli import pipeline_main; pipeline_main(prog_name='superflow-pipeline')")


def make_world(root: Path, samples: int) -> Path:
    from superflow.synth.config import SynthConfig
    from superflow.synth.generate import generate_world

    world = root / f"world-{samples}"
    if not (world / "v1.0-trainval" / "sample.json").is_file():
        generate_world(SynthConfig(out=world, scenes=1, keyframes=samples, image_width=192, image_height=108, azimuth_steps=180))
    return world


def log_times(stderr: str) -> dict[str, float]:
    """Time stamps of the first log lines that mark the run's phases."""
    marks = {"tables": "loaded nuScenes", "planned": "plan: "}
    found: dict[str, float] = {}
    for line in stderr.splitlines():
        match = LOG_STAMP.match(line)
        if match is None:
            continue
        stamp = time.mktime(time.strptime(match.group(1), "%Y-%m-%d %H:%M:%S")) + int(match.group(2)) / 1000
        for key, text in marks.items():
            if key not in found and match.group(4).startswith(text):
                found[key] = stamp
    return found


def one_pass(command: list[str], world: Path, out: Path, scheduler: str, env: dict[str, str]) -> dict[str, float | str]:
    shutil.rmtree(out, ignore_errors=True)
    args = ["run", "--dataset", "nuscenes", "--dataroot", str(world), "--version", "v1.0-trainval", "--out", str(out),
            "--workers", "2", "--scheduler", scheduler, "--no-progress"]
    launched = time.time()
    proc = subprocess.run([*command, *args], capture_output=True, text=True, env=env, check=False, cwd=out.parent)
    ended = time.time()
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    sidecars = [json.loads(p.read_text()) for p in (out / "work" / "stages").glob("*/*.json")]
    first = min(s["started_at"] for s in sidecars)
    last = max(s["finished_at"] for s in sidecars)
    marks = log_times(proc.stderr)
    summary_line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("start-up ")), "")
    return {
        "total": ended - launched,
        "imports+tables": marks["tables"] - launched,
        "planning": marks["planned"] - marks["tables"],
        "workers": first - marks["planned"],
        "before first task": first - launched,
        "work": last - first,
        "exit": ended - last,
        "summary": summary_line,
    }


def medians(passes: list[dict[str, float | str]]) -> dict[str, float]:
    keys = [k for k in passes[0] if k != "summary"]
    return {k: statistics.median(float(p[k]) for p in passes) for k in keys}


def import_profile(python: str, env: dict[str, str], modules: str) -> tuple[float, float, dict[str, float]]:
    """(bare interpreter start s, wall s to import `modules`, cumulative import s of the heavy libraries)."""
    started = time.time()
    cwd = tempfile.gettempdir()  # not a checkout: `-c` puts the working directory on sys.path
    subprocess.run([python, "-c", "pass"], check=True, env=env, cwd=cwd)
    bare = time.time() - started
    started = time.time()
    proc = subprocess.run([python, "-X", "importtime", "-c", f"import {modules}"], capture_output=True, text=True, env=env, check=False, cwd=cwd)
    if proc.returncode != 0:
        raise SystemExit(f"`import {modules}` failed:\n{proc.stderr[-2000:]}")
    wall = time.time() - started
    heavy: dict[str, float] = {}
    for line in proc.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[2].strip() in HEAVY:
            heavy[parts[2].strip()] = int(parts[1]) / 1e6
    return bare, wall, heavy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--schedulers", default="processes,threads,sync")
    parser.add_argument("--python", default=sys.executable)
    parser.add_argument("--prestart", action="store_true", help="also a processes pass that prestarts the forkserver")
    parser.add_argument("--world", type=Path, default=Path(tempfile.gettempdir()) / "superflow_bench_startup")
    parser.add_argument("--modules", default="superflow.pipeline.run.graph", help="what the workers import (for -X importtime)")
    args = parser.parse_args()

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    world = make_world(args.world, args.samples)
    cli = str(Path(args.python).parent / "superflow-pipeline")
    bare, wall, heavy = import_profile(args.python, env, args.modules)
    print(f"python {args.python}; {args.samples} samples; {args.repeats} repeats; {os.cpu_count()} cores; OMP_NUM_THREADS=1")
    print(f"interpreter start {bare:.2f} s; `import {args.modules}` {wall:.2f} s (process wall), of which "
          + ", ".join(f"{name} {s:.2f}" for name, s in sorted(heavy.items(), key=lambda kv: -kv[1])))

    modes = [(s, [cli]) for s in args.schedulers.split(",")]
    if args.prestart:
        modes.insert(1, ("processes", [args.python, "-c", PRESTART]))
    header = ["total", "imports+tables", "planning", "workers", "before first task", "work", "exit"]
    print(f"{'mode':<22}" + "".join(f"{h:>18}" for h in header))
    for scheduler, command in modes:
        label = scheduler + ("+prestart" if command[0] != cli else "")
        passes = [one_pass(command, world, args.world / "out", scheduler, env) for _ in range(args.repeats)]
        figures = medians(passes)
        print(f"{label:<22}" + "".join(f"{figures[h]:>16.2f} s" for h in header))
        if passes[-1]["summary"]:
            print(f"{'':<22}last summary: {passes[-1]['summary']}")


if __name__ == "__main__":
    main()
