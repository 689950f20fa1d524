"""Benchmark: peak memory (RSS) of a worker process running the pipeline, by work-unit size.

A worker holds one work unit at a time: every stage reads its unit's inputs whole, so the peak should
grow with `units.max_samples` and not with the size of the dataset. Each measurement is a fresh child
process running `run_preprocess` with the sync scheduler (the child is the worker: one thread, as a
dask worker runs); its peak RSS is the `ru_maxrss` the kernel reports for that child (`os.wait4`).
Linux carries a process's high-water mark across exec, so a child's figure starts at its parent's RSS
when it was spawned: this parent therefore imports the standard library only, and the world, the
stage list and the store sizes come from children too (the parent's own peak is printed as a check).

Measured, on the real-size synthetic world of `bench_pipeline.py` (cached in `--world`; 12 keyframes
by default, so the per-sample growth stands out of the allocator's noise; generating them takes ~2 min
once):
    floor        imports, superpixel backend and teacher built, nothing run;
    unit size k  the whole pipeline on one unit of k samples, for each of `--unit-sizes`;
    dataset size the middle unit size over all `--samples` keyframes (several units) against one unit
                 of that size: equal peaks mean no growth with the dataset;
    per stage    at the largest unit size, each stage alone in its own child (upstream already stored);
    compress     the middle unit size with `RunOptions(compress=True)`.
A straight line through the unit-size peaks projects the peak of the default 40-sample unit.

Usage:
    .venv/bin/python benchmarks/bench_memory.py [--samples 12] [--unit-sizes 1,4,12]
        [--image-size 1600x900] [--world /tmp/superflow_bench_world]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

GIB = float(1 << 30)
TARGET_GIB = 2.0


# ----- the children -------------------------------------------------------------------------------
def _pin_threads() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _held_per_sample(work: Path, unit_samples: int) -> dict[str, float]:
    """MiB per sample that each stage holds for its whole unit: the stored files of the stages it reads
    (each is read whole) plus its own output, from an uncompressed work store of one unit."""
    from superflow.pipeline.run.graph import STAGES

    def mib(path: Path) -> float:
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / float(1 << 20)

    producer = {name: stage.name for stage in STAGES for name in stage.outputs}
    size = {stage.name: mib(work / "stages" / stage.name) for stage in STAGES}
    return {stage.name: (sum(size[r] for r in {producer[i] for i in stage.inputs if i in producer})
                         + size[stage.name]) / unit_samples for stage in STAGES}


def child(spec: dict[str, Any]) -> dict[str, Any]:
    """Do what `spec["mode"]` says in this process and return what the parent needs as JSON."""
    import logging

    logging.basicConfig(level=logging.WARNING)
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_pipeline import DEFAULT_UNIT_SAMPLES, ensure_world, pipeline_config

    from superflow.pipeline.dag import RunOptions
    from superflow.pipeline.run.graph import stage_names
    from superflow.pipeline.run.preprocess import run_preprocess
    from superflow.pipeline.run.model_inputs import ModelInputs

    mode = spec["mode"]
    if mode == "world":
        ensure_world(Path(spec["world"]), int(spec["samples"]), int(spec["width"]), int(spec["height"]))
        return {"stages": list(stage_names()), "default_unit": DEFAULT_UNIT_SAMPLES}
    if mode == "held":
        return {"held": _held_per_sample(Path(spec["work"]), int(spec["unit_samples"]))}
    _pin_threads()
    config = pipeline_config(Path(spec["world"]), int(spec["unit_samples"]))
    if mode == "floor":
        models = ModelInputs(config.superpixels, config.features.teacher)
        models.segmenter(None)  # type: ignore[arg-type]
        models.teacher(None)  # type: ignore[arg-type]
    else:
        stage = None if mode == "all" else mode
        # Intermediates kept: the stage runs read them, and the per-stage sizes are reported.
        options = RunOptions(scheduler="sync", progress=False, stage=stage, limit=spec.get("limit"),
                             compress=bool(spec.get("compress", False)), keep_intermediates=True)
        result = run_preprocess(config, spec["out"], options)
        if not result.summary.ok:
            raise SystemExit(result.summary.format())
    return {"self_maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}


# ----- the parent ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Peak:
    rss_gib: float  # the child's ru_maxrss, from wait4
    seconds: float  # the child's wall time, imports included
    report: dict[str, Any]


def measure(spec: dict[str, Any]) -> Peak:
    """Run one child and return its peak RSS as the kernel accounts it, and what it printed."""
    started = time.perf_counter()
    proc = subprocess.Popen([sys.executable, __file__, "--child", json.dumps(spec)], stdout=subprocess.PIPE)
    assert proc.stdout is not None
    output = proc.stdout.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here; keeps Popen from waiting again
    if proc.returncode != 0:
        raise SystemExit(f"child {spec} failed with exit code {proc.returncode}")
    report = json.loads(output.strip().splitlines()[-1])
    return Peak(usage.ru_maxrss * 1024 / GIB, time.perf_counter() - started, report)


def folder_mib(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / float(1 << 20)


def line_fit(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """Least-squares (slope, intercept); (0, mean) for a single point."""
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else 0.0
    return slope, my - slope * mx


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=12, help="keyframes of the world used (one scene)")
    parser.add_argument("--unit-sizes", default="1,4,12", help="units.max_samples values, comma-separated")
    parser.add_argument("--image-size", default="1600x900", help="camera WIDTHxHEIGHT")
    parser.add_argument("--world", type=Path, default=Path("/tmp/superflow_bench_world"), help="world cache folder")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(json.loads(args.child))))
        return 0

    width, height = (int(v) for v in args.image_size.lower().split("x"))
    world = str(args.world)
    info = measure({"mode": "world", "world": world, "samples": args.samples, "width": width, "height": height})
    stages, default_unit = info.report["stages"], int(info.report["default_unit"])
    sizes = sorted({min(int(s), args.samples) for s in args.unit_sizes.split(",")})
    largest, mid = sizes[-1], sizes[len(sizes) // 2]
    scratch = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    print(f"world {world}: first {args.samples} keyframes, 6 cameras at {width}x{height}; one child process per "
          "figure, sync scheduler, one thread\n", flush=True)
    try:
        base = {"world": world, "mode": "all"}
        python = measure({"mode": "held", "work": str(scratch / "none"), "unit_samples": 1})
        floor = measure({**base, "unit_samples": largest, "mode": "floor"})
        print(f"python + the project's imports (no stage) {python.rss_gib:6.3f} GiB", flush=True)
        print(f"floor (imports, backend, teacher built)   {floor.rss_gib:6.3f} GiB", flush=True)
        by_size: dict[int, Peak] = {}
        for k in sizes:  # one unit of k samples each
            out = scratch / f"size{k}"
            by_size[k] = measure({**base, "unit_samples": k, "out": str(out), "limit": k})
            print(f"whole pipeline, one unit of {k:3d} samples   {by_size[k].rss_gib:6.3f} GiB peak "
                  f"({by_size[k].seconds:.0f} s wall; work store {folder_mib(out / 'work'):.0f} MiB)", flush=True)
        units = -(-args.samples // mid)
        dataset = measure({**base, "unit_samples": mid, "out": str(scratch / "dataset"), "limit": args.samples})
        print(f"whole pipeline, {units} units of {mid:3d} samples  {dataset.rss_gib:6.3f} GiB peak "
              f"(vs {by_size[mid].rss_gib:.3f} GiB for one such unit)", flush=True)
        stage_peaks: dict[str, Peak] = {}
        staged = scratch / "staged"
        for name in stages:
            stage_peaks[name] = measure({**base, "unit_samples": largest, "out": str(staged), "mode": name,
                                         "limit": largest})
            print(f"stage {name:12s} alone, unit of {largest:3d}   {stage_peaks[name].rss_gib:6.3f} GiB "
                  f"(+{stage_peaks[name].rss_gib - floor.rss_gib:.3f} over the floor)", flush=True)
        held = measure({"mode": "held", "work": str(staged / "work"), "unit_samples": largest}).report["held"]
        packed = scratch / "compressed"
        compressed = measure({**base, "unit_samples": mid, "out": str(packed), "compress": True, "limit": mid})
        plain_mib, packed_mib = folder_mib(scratch / f"size{mid}" / "work"), folder_mib(packed / "work")
        print(f"compress=True, one unit of {mid:3d}            {compressed.rss_gib:6.3f} GiB "
              f"(vs {by_size[mid].rss_gib:.3f}; work store {packed_mib:.0f} MiB vs {plain_mib:.0f} MiB; "
              f"{compressed.seconds:.0f} s vs {by_size[mid].seconds:.0f} s wall)", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    print("\nstored MiB per sample each stage holds for its whole unit (its inputs' work files + its output):")
    print("  " + ", ".join(f"{name} {mib:.1f}" for name, mib in held.items()))
    slope, intercept = line_fit([float(k) for k in sizes], [by_size[k].rss_gib for k in sizes])
    at_default = intercept + slope * default_unit
    top = max(stage_peaks, key=lambda s: stage_peaks[s].rss_gib)
    print(f"peak RSS = {intercept:.3f} GiB + {1024 * slope:.1f} MiB per sample of the unit "
          f"(fit over unit sizes {sizes})")
    print(f"projected peak of a {default_unit}-sample unit (the default units.max_samples): {at_default:.2f} GiB; "
          f"target < {TARGET_GIB:.0f} GiB -> {'met' if at_default < TARGET_GIB else 'MISSED'}")
    if slope > 0:
        print(f"largest unit under {TARGET_GIB:.0f} GiB by the fit: {int((TARGET_GIB - intercept) / slope)} samples")
    print(f"the stage with the highest peak: {top} ({stage_peaks[top].rss_gib:.3f} GiB at a unit of {largest})")
    parent = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / float(1 << 20)
    print(f"(this parent's own peak, which every child starts from: {parent:.3f} GiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
