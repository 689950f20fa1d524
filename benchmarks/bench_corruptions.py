"""Benchmark: time to corrupt one ~34k-point scan, for every nuScenes-C corruption and severity.

One thread. The scan is either procedural (default: a 32-beam HDL-32E-like sweep, 32 rings x 1085
azimuths = 34,720 points: a ground plane 1.8 m below the sensor out to 60 m, with cars and walls, and
nuScenes-like intensities) or the first scan of a shard / scans folder (``--data D``). Each
(corruption, severity) runs once as warm-up, which also builds and caches its physics table (snow's
flakes; that first time is printed apart; fog's six integral tables are built before all), then
``--repeats`` times with fresh seeds. Printed: the medians of wall-clock and CPU time (on a shared
machine other jobs stretch the wall clock far more than the process's CPU time), and of the last
repeat the points out, the ground-class points out (by source row; wet ground and snow drop those under
the noise line) and the points moved. The tables are cached in ``--cache`` (a temporary folder by
default, so the build times are real).

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_corruptions.py [--repeats 7] [--data D] [--cache DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from superflow.schemas.constants import CLASS_NAMES  # noqa: E402


def procedural_scan(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(34720, 5) points x, y, z, intensity 0..255, ring and (N,) labels (nuScenes 16-class ids)."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(np.linspace(-30.67, 10.67, 32))
    azimuth = np.linspace(-np.pi, np.pi, 1085, endpoint=False)
    e, a = np.meshgrid(elevation, azimuth, indexing="ij")
    ground = np.where(e < 0, 1.8 / np.sin(-np.minimum(e, -1e-3)), np.inf)
    wall = 25.0 + 10.0 * np.abs(np.sin(3 * a))  # buildings around the road
    car = np.where((np.abs(np.sin(a * 6)) < 0.15) & (e > np.deg2rad(-12)), 8.0 + 4 * np.abs(np.cos(a)), np.inf)
    hit = np.minimum(np.minimum(ground, wall / np.cos(e)), car)
    names = {n: i + 1 for i, n in enumerate(CLASS_NAMES)}
    label = np.where(hit == car, names["car"], np.where(hit == ground, names["driveable_surface"], names["manmade"]))
    distance = np.minimum(hit, 60.0) + rng.normal(0, 0.01, e.shape)
    label = np.where((label == names["driveable_surface"]) & (np.cos(a) < 0), names["sidewalk"], label)
    intensity = np.clip(np.where(label == names["car"], 30, np.where(label == names["manmade"], 20, 5))
                        + rng.normal(0, 3, e.shape), 0, 255)
    xyz = np.stack([distance * np.cos(e) * np.cos(a), distance * np.cos(e) * np.sin(a), distance * np.sin(e)], axis=-1)
    ring = np.broadcast_to(np.arange(32)[:, None], e.shape)
    points = np.concatenate([xyz, intensity[..., None], ring[..., None]], axis=-1).reshape(-1, 5)
    return points.astype(np.float32), label.ravel().astype(np.uint8)


def data_scan(data: str):
    """The first scan of a shard or scans folder, as the evaluation reads it (and its context)."""
    from superflow.trainer.downstream.scans import ScanReader, load_scan_index
    from superflow.trainer.robustness.reader import CorruptedReader

    index = load_scan_index(data)
    reader = CorruptedReader(ScanReader(index), "fog", "light", seed=0)
    scan, points = reader.points(index.scans[0].token)
    return points, scan.label, reader.context


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--data", default=None, help="shard or scans folder (default: a procedural scan)")
    parser.add_argument("--cache", default=None, help="table cache folder (default: a fresh temporary one)")
    args = parser.parse_args()
    os.environ["SUPERFLOW_CACHE_DIR"] = args.cache or tempfile.mkdtemp(prefix="bench_corruptions_")
    import torch

    torch.set_num_threads(1)
    from superflow.trainer.robustness.dataset import scan_context
    from superflow.trainer.robustness.table import CORRUPTIONS, SEVERITIES, corrupt

    if args.data:
        points, labels, context = data_scan(args.data)
        source = args.data
    else:
        points, labels = procedural_scan()
        context = scan_context(CLASS_NAMES, "nuscenes/procedural")
        source = "procedural 32-beam sweep"
    print(f"scan: {source}, {points.shape[0]} points, {context.num_rings} rings; one thread; "
          f"median of {args.repeats}; table cache {os.environ['SUPERFLOW_CACHE_DIR']}")
    from superflow.trainer.robustness.fog import ALPHAS, lookup

    tic, cpu = time.perf_counter(), time.process_time()
    for alpha in ALPHAS:  # fog draws alpha per scan: build all six tables before timing
        lookup(alpha)
    print(f"fog integral tables, all {len(ALPHAS)} alphas: built in {time.perf_counter() - tic:.1f} s "
          f"({time.process_time() - cpu:.1f} s CPU)")
    from superflow.trainer.robustness.base import ground_mask

    ground = ground_mask(labels, context)
    print(f"points in {points.shape[0]}, ground points in {int(ground.sum())}")
    print(f"{'corruption':16s} {'severity':9s} {'first (ms)':>11s} {'median (ms)':>12s} {'CPU (ms)':>9s} "
          f"{'points out':>11s} {'ground out':>11s} {'moved':>7s}")
    for entry in CORRUPTIONS:
        for severity in SEVERITIES:
            tic = time.perf_counter()
            corrupt(points, labels, name=entry.name, severity=severity, context=context, rng=np.random.default_rng(0))
            first = time.perf_counter() - tic
            times, cpu_times = [], []
            for repeat in range(args.repeats):
                tic, cpu = time.perf_counter(), time.process_time()
                out = corrupt(points, labels, name=entry.name, severity=severity, context=context,
                              rng=np.random.default_rng(repeat + 1))
                times.append(time.perf_counter() - tic)
                cpu_times.append(time.process_time() - cpu)
            print(f"{entry.name:16s} {severity:9s} {1000 * first:11.1f} {1000 * statistics.median(times):12.1f} "
                  f"{1000 * statistics.median(cpu_times):9.1f} "
                  f"{out.num_points:11d} {int(ground[out.source].sum()):11d} {int(out.moved.sum()):7d}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
