"""Benchmark: what the Waymo v2 adapter costs per frame, in time and memory, and how far its camera model
(the global-shutter approximation) is from the shipped rolling-shutter `lidar_camera_projection`.

Writes a synthetic v2 download (one segment, the real TOP range-image size 64 x 2650 by default) with
`superflow.synth.waymo`, then for every frame, in a fresh adapter each time (nothing cached):

  record   the frame's `KeyframeRecord` (vehicle pose, five camera calibrations and poses)
  points   TOP's range images -> points (both returns, per-pixel poses, labels)
  images   the five JPEGs read from `camera_image` and decoded

and prints the median seconds of each, the peak of Python-tracked memory (numpy included, `tracemalloc`)
while one frame is read, the peak RSS of a fresh process reading every frame (a worker's), and the
component files' sizes. `--projection` also
compares, for every point seen by a camera, the adapter's pixel with the one `lidar_camera_projection`
ships (median, 95th percentile, max, in pixels).

The synthetic camera images are small (`--image-width`), so `images` and the camera_image file are far
below a real segment's (full-size JPEGs); the range images are full size.

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_waymo.py [--frames 6] [--top 64x2650]
        [--image-width 192] [--projection] [--out /tmp/superflow_bench_waymo]
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import shutil
import statistics
import time
import tracemalloc
from pathlib import Path

import numpy as np

from superflow.pipeline.base.geometry import project_to_image
from superflow.pipeline.datasets.waymo import columns as col
from superflow.pipeline.datasets.waymo.adapter import WaymoAdapter
from superflow.synth.waymo import write_synthetic_waymo


def read_frame(root: Path, token: str) -> dict[str, float]:
    """Seconds of each step of one frame, in a fresh adapter."""
    adapter = WaymoAdapter(root)
    times: dict[str, float] = {}
    start = time.perf_counter()
    record = adapter.record(token)
    times["record"] = time.perf_counter() - start
    start = time.perf_counter()
    adapter.scan(record)
    times["points"] = time.perf_counter() - start
    start = time.perf_counter()
    for camera in record.cameras:
        adapter.image(camera)
    times["images"] = time.perf_counter() - start
    return times


def peak_bytes(root: Path, token: str) -> int:
    """Peak Python-tracked bytes while one frame (record, points, images) is read."""
    tracemalloc.start()
    read_frame(root, token)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak


def _peak_rss() -> int:
    """This process's peak RSS in bytes (VmHWM: unlike ru_maxrss it does not carry the parent's peak
    over a fork + exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _read_all(root: Path, tokens: list[str], queue: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    before = _peak_rss()
    for token in tokens:
        read_frame(root, token)
    queue.put((before, _peak_rss()))


def worker_peak_rss(root: Path, tokens: list[str]) -> tuple[int, int]:
    """Peak RSS (bytes) of a fresh process, as a pipeline worker is (spawned, so the writer's memory is not
    in it): after its imports, and after it read every frame."""
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    process = context.Process(target=_read_all, args=(root, tokens, queue))
    process.start()
    peaks = queue.get()
    process.join()
    return peaks


def projection_errors(root: Path, tokens: list[str]) -> np.ndarray:
    """Pixel distance between the adapter's projection and `lidar_camera_projection`, over every
    (point, camera) pair both put in the image (return 1 only: the shipped image is per return)."""
    from superflow.pipeline.datasets.waymo.options import WaymoOptions

    adapter = WaymoAdapter(root, options=WaymoOptions(returns=(1,)))
    errors = []
    for token in tokens:
        record, cloud = adapter.record(token), adapter.points(token)
        segment, timestamp, _ = adapter._where(token)
        shipped = adapter.reader(segment).range_images(col.LIDAR_CAMERA_PROJECTION, timestamp, col.TOP, (1,),
                                                       np.float32)[1]
        theirs = shipped[cloud.ring, cloud.column]
        for number, camera in enumerate(record.cameras, start=1):
            uv, _, keep = project_to_image(camera.cam_from_lidar, camera.intrinsics, cloud.xyz, camera.width,
                                           camera.height, distortion=camera.distortion)
            for slot in (0, 1):
                both = keep & (theirs[:, 3 * slot] == number)
                errors.append(np.hypot(*(uv[both] - theirs[both, 3 * slot + 1:3 * slot + 3]).T))
    return np.concatenate(errors)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--top", default="64x2650", help="TOP range image ROWSxCOLUMNS")
    parser.add_argument("--image-width", type=int, default=192)
    parser.add_argument("--projection", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("/tmp/superflow_bench_waymo"))
    args = parser.parse_args(argv)
    rows, columns = (int(v) for v in args.top.lower().split("x"))
    shutil.rmtree(args.out, ignore_errors=True)
    start = time.perf_counter()
    write_synthetic_waymo(args.out, splits=(("training", 1),), frames=args.frames, top_size=(rows, columns),
                                  image_width=args.image_width)
    print(f"synthetic download: 1 segment, {args.frames} frames, TOP {rows}x{columns}, images "
          f"{args.image_width} px wide, written in {time.perf_counter() - start:.1f} s", flush=True)
    tokens = [t for s in WaymoAdapter(args.out).scenes() for t in s.sample_tokens]
    folder = args.out / "training"
    for tag in sorted(p.name for p in folder.iterdir()):
        size = sum(f.stat().st_size for f in (folder / tag).glob("*.parquet"))
        print(f"  {tag:<24} {size / 2**20:8.2f} MiB")
    steps = [read_frame(args.out, t) for t in tokens]
    points = len(WaymoAdapter(args.out).points(tokens[0]))
    print(f"per frame (median of {len(tokens)}, fresh adapter each; {points} points in frame 0):")
    for name in ("record", "points", "images"):
        print(f"  {name:<8} {statistics.median(s[name] for s in steps) * 1e3:8.1f} ms")
    total = statistics.median(sum(s.values()) for s in steps)
    print(f"  total    {total * 1e3:8.1f} ms  ({1 / total:.1f} frames/s on one core)")
    peak = peak_bytes(args.out, tokens[len(tokens) // 2])
    imported, read = worker_peak_rss(args.out, tokens)
    print(f"peak traced memory while reading one frame: {peak / 2**20:.1f} MiB; peak RSS of a fresh process: "
          f"{imported / 2**20:.0f} MiB after the imports, {read / 2**20:.0f} MiB after reading every frame")
    if args.projection:
        error = projection_errors(args.out, tokens)
        print(f"global shutter vs lidar_camera_projection over {error.size} (point, camera) pairs: median "
              f"{np.median(error):.3f} px, p95 {np.percentile(error, 95):.3f} px, max {error.max():.3f} px "
              f"(images {args.image_width} px wide: the pixel error grows with the width)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
