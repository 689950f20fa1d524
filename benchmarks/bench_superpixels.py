"""Benchmark: skimage SLIC (SLidR's reference) against the coarse-to-fine fast path, single thread.

Both run on the same images, one after the other, with one thread for OpenCV, OpenMP and BLAS.
Times are medians over images of the best of `--repeat` runs, wall-clock and CPU; the pass/fail
line uses CPU time, which other jobs on a shared machine barely disturb.
Beside the default fast path: `slic_fast_full_res` (`full_resolution_pass`: boundaries settled at full
resolution) and `slic_fast_no_refine` (the upsampled coarse labels).
Quality is measured against ground-truth segment maps: boundary recall (r = 2 px), achievable
segmentation accuracy, undersegmentation error, the number of segments, and the boundary density
(fraction of pixels on a superpixel boundary: a noisy boundary would buy recall with density).

Sources of images with ground truth:
    blocky  rendered street-like scenes of flat shapes with texture, noise and a light gradient
            (default; truth = the painted shape ids);
    synth   the six cameras of one keyframe of `superflow.synth` (ray-cast world; truth =
            (raw class, object id) pairs; generating the world takes ~20 s);
    photos  six photographs scikit-image ships (`photo_world.PHOTOS`, resized) and a JPEG of uniform
            random noise: no ground truth, so BR/ASA/UE print as nan and the explained colour
            variation (EV) and the segment count are the quality figures.

Usage:
    .venv/bin/python benchmarks/bench_superpixels.py [--images 6] [--source blocky|synth|photos] [--check]
"""

from __future__ import annotations

import os

# One thread everywhere, set before numpy / OpenCV / scikit-image load their thread pools.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # photo_world.py sits beside this script
from photo_world import PHOTOS, explained_variation, photograph  # noqa: E402

from superflow.pipeline.superpixels.settings import FastSlicConfig, SlicConfig  # noqa: E402
from superflow.pipeline.superpixels.slic import slic_fast, slic_reference  # noqa: E402
from superflow.pipeline.superpixels.quality import (  # noqa: E402
    achievable_segmentation_accuracy,
    boundary_map,
    boundary_recall,
    undersegmentation_error,
)
from superflow.pipeline.superpixels.result import SuperpixelResult  # noqa: E402

Method = Callable[[np.ndarray], SuperpixelResult]


class _Painter:
    """Paints filled shapes into an image and its ground-truth id map, one new id per shape."""

    def __init__(self, height: int, width: int, rng: np.random.Generator) -> None:
        self.image = np.zeros((height, width, 3), dtype=np.float32)
        self.truth = np.zeros((height, width), dtype=np.int32)
        self.rng = rng
        self.next_id = 0

    def paint(self, draw: Callable[[np.ndarray], object], colour: np.ndarray, texture: float) -> None:
        mask = np.zeros(self.truth.shape, dtype=np.uint8)
        draw(mask)
        inside = mask.astype(bool)
        self.truth[inside] = self.next_id
        self.next_id += 1
        noise = self.rng.normal(0.0, texture, (int(inside.sum()), 3)).astype(np.float32)
        self.image[inside] = np.asarray(colour, dtype=np.float32) + noise


def _pick(rng: np.random.Generator, low: float, high: float) -> int:
    """An integer in [low, high), or low when the range is empty (tiny images)."""
    return int(rng.integers(int(low), max(int(low) + 1, int(high))))


def render_blocky_scene(seed: int, height: int = 900, width: int = 1600) -> tuple[np.ndarray, np.ndarray]:
    """A street-like scene of flat shapes: sky, terrain, road and pavements, buildings with windows,
    trees, cars with windows and wheels, poles; per-shape texture, a lighting gradient and sensor noise.
    Sizes are designed for 1600x900 and scale with the image.

    Returns:
        image (H, W, 3) uint8 RGB and truth (H, W) int32 shape ids.
    """
    rng = np.random.default_rng(seed)
    p = _Painter(height, width, rng)
    k = min(height / 900, width / 1600)  # length unit relative to the design size
    horizon = int(height * rng.uniform(0.35, 0.5))
    sky = rng.uniform([120, 150, 190], [170, 200, 240])
    p.paint(lambda m: cv2.rectangle(m, (0, 0), (width, horizon), 1, -1), sky, 3)
    p.image[:horizon] += (np.arange(horizon, dtype=np.float32)[:, None, None] / horizon) * 30.0
    terrain = rng.uniform([90, 110, 60], [120, 140, 90])
    p.paint(lambda m: cv2.rectangle(m, (0, horizon), (width, height), 1, -1), terrain, 10)
    vx, a, b = int(width * rng.uniform(0.4, 0.6)), int(30 * k), int(45 * k)
    left = np.array([[vx - a, horizon], [vx - b, horizon], [-width // 3, height], [-width // 8, height]], np.int32)
    right = np.array([[vx + a, horizon], [vx + b, horizon], [width * 4 // 3, height], [width * 9 // 8, height]],
                     np.int32)
    road = np.array([[vx - a, horizon], [vx + a, horizon], [width * 9 // 8, height], [-width // 8, height]], np.int32)
    for polygon, lo, hi in ((left, 150, 190), (right, 150, 190), (road, 70, 100)):
        p.paint(lambda m, poly=polygon: cv2.fillPoly(m, [poly], 1), rng.uniform(lo, hi, 3), 6)
    for _ in range(_pick(rng, 8, 14)):  # buildings along the horizon, with windows
        w, h, x = _pick(rng, 80 * k, 300 * k), _pick(rng, 60 * k, horizon - 20 * k), _pick(rng, -50 * k, width)
        p.paint(lambda m: cv2.rectangle(m, (x, horizon - h), (x + w, horizon + 5), 1, -1), rng.uniform(40, 220, 3), 5)
        for _ in range(_pick(rng, 0, 4)):
            wx, wy = x + _pick(rng, 5 * k, w - 30 * k), horizon - h + _pick(rng, 5 * k, h - 30 * k)
            p.paint(lambda m: cv2.rectangle(m, (wx, wy), (wx + int(20 * k), wy + int(25 * k)), 1, -1),
                    rng.uniform(20, 80, 3), 3)
    for _ in range(_pick(rng, 3, 7)):  # trees: strongly textured ellipses
        cx, cy = _pick(rng, 0, width), horizon - _pick(rng, 0, 100 * k)
        axes = (_pick(rng, 40 * k, 120 * k), _pick(rng, 40 * k, 140 * k))
        leaves = rng.uniform([30, 90, 30], [70, 150, 70])
        p.paint(lambda m: cv2.ellipse(m, (cx, cy), axes, 0, 0, 360, 1, -1), leaves, 14)
    for _ in range(_pick(rng, 4, 9)):  # cars, bigger when nearer the bottom
        y1 = _pick(rng, horizon + 20 * k, height)
        w = int(k * (80 + 400 * (y1 - horizon) / (height - horizon)))
        h, x = int(w * rng.uniform(0.4, 0.6)), _pick(rng, -w // 2, width)
        p.paint(lambda m: cv2.rectangle(m, (x, y1 - h), (x + w, y1), 1, -1), rng.uniform(20, 235, 3), 4)
        p.paint(lambda m: cv2.rectangle(m, (x + w // 6, y1 - h), (x + 5 * w // 6, y1 - 2 * h // 3), 1, -1),
                rng.uniform(10, 60, 3), 3)
        for wx in (x + w // 5, x + 4 * w // 5):
            p.paint(lambda m, cx=wx: cv2.circle(m, (cx, y1), max(2, h // 5), 1, -1), np.full(3, 25.0), 3)
    for _ in range(_pick(rng, 3, 8)):  # thin poles
        x, w, y1 = _pick(rng, 0, width), _pick(rng, max(2, 5 * k), max(3, 14 * k)), _pick(rng, horizon + 10 * k, height)
        top = y1 - _pick(rng, 200 * k, 500 * k)
        p.paint(lambda m: cv2.rectangle(m, (x, top), (x + w, y1), 1, -1), rng.uniform(60, 200, 3), 3)
    columns = np.linspace(-1.0, 1.0, width, dtype=np.float32)[None, :, None]
    image = p.image * (1.0 + 0.08 * columns) + rng.normal(0.0, 3.0, p.image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8), p.truth


def blocky_images(count: int, height: int, width: int) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    for seed in range(count):
        image, truth = render_blocky_scene(seed, height, width)
        yield f"blocky-{seed}", image, truth


def synth_images(count: int, height: int, width: int) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """Camera images of a generated synthetic world (one keyframe per scene, six cameras each)."""
    from superflow.synth.generate import generate_world
    from superflow.synth.config import SynthConfig
    from superflow.synth.ground_truth import load_camera_gt

    out = Path(tempfile.mkdtemp(prefix="bench_superpixels_"))
    scenes = max(1, -(-count // 6))
    config = SynthConfig(out=out, scenes=scenes, keyframes=1, image_width=width, image_height=height, azimuth_steps=64)
    generate_world(config)
    records = json.loads((out / config.version / "sample_data.json").read_text())
    cameras = [r for r in records if r["filename"].startswith("samples/CAM")][:count]
    for record in cameras:
        bgr = cv2.imread(str(out / record["filename"]), cv2.IMREAD_COLOR)
        truth = load_camera_gt(out, config.version, record["token"])
        segments = truth.raw_class.astype(np.int64) * 65536 + truth.instance
        yield record["filename"].split("/")[1], cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), segments


def photo_images(count: int, height: int, width: int) -> Iterator[tuple[str, np.ndarray, np.ndarray | None]]:
    """The photographs of `photo_world.PHOTOS`, then a JPEG of uniform noise; no ground truth."""
    for name in PHOTOS[:count]:
        yield name, photograph(name, width, height), None
    if count > len(PHOTOS):
        noise = np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8)
        ok, jpeg = cv2.imencode(".jpg", noise)
        yield "jpeg-noise", np.ascontiguousarray(cv2.imdecode(jpeg, cv2.IMREAD_COLOR)[:, :, ::-1]), None


def _measure(method: Method, image: np.ndarray, truth: np.ndarray | None, repeat: int) -> dict[str, float]:
    """Quality of one result and the best of `repeat` timings, wall-clock and CPU (this process):
    on a shared machine other load stretches wall time but barely the CPU time."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        start_wall, start_cpu = time.perf_counter(), time.process_time()
        result = method(image)
        cpu = min(cpu, time.process_time() - start_cpu)
        wall = min(wall, time.perf_counter() - start_wall)
    nan = float("nan")
    return {
        "seconds": wall,
        "cpu_seconds": cpu,
        "boundary_recall": nan if truth is None else boundary_recall(result.segments, truth, tolerance=2),
        "asa": nan if truth is None else achievable_segmentation_accuracy(result.segments, truth),
        "undersegmentation": nan if truth is None else undersegmentation_error(result.segments, truth),
        "segments": float(result.n_segments),
        "boundary_density": float(boundary_map(result.segments).mean()),
        "explained_variation": explained_variation(image, result.segments),
    }


def run(
    methods: dict[str, Method], images: Iterator[tuple[str, np.ndarray, np.ndarray]], repeat: int = 1
) -> dict[str, list[dict[str, float]]]:
    """Every method on every image, in turn, with one untimed warm-up call each (OpenCV builds its
    colour tables on first use)."""
    rows: dict[str, list[dict[str, float]]] = {name: [] for name in methods}
    warmed = False
    for label, image, truth in images:
        if not warmed:
            for method in methods.values():
                method(image)
            warmed = True
        for name, method in methods.items():
            rows[name].append(_measure(method, image, truth, repeat))
        print(f"  {label}: " + ", ".join(f"{n} {rows[n][-1]['seconds'] * 1e3:.0f} ms "
                                         f"{rows[n][-1]['segments']:.0f} segments" for n in methods), flush=True)
    return rows


def summarise(rows: dict[str, list[dict[str, float]]], reference: str) -> dict[str, dict[str, float]]:
    """Median wall and CPU time per image and mean quality per method; speed-ups against `reference`."""
    summary = {}
    for name, entries in rows.items():
        summary[name] = {
            "median_ms": 1e3 * statistics.median(e["seconds"] for e in entries),
            "median_cpu_ms": 1e3 * statistics.median(e["cpu_seconds"] for e in entries),
        }
        for key in ("boundary_recall", "asa", "undersegmentation", "segments", "boundary_density",
                    "explained_variation"):
            summary[name][key] = statistics.fmean(e[key] for e in entries)
    for name in summary:
        summary[name]["speedup"] = summary[reference]["median_ms"] / summary[name]["median_ms"]
        summary[name]["cpu_speedup"] = summary[reference]["median_cpu_ms"] / summary[name]["median_cpu_ms"]
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--images", type=int, default=6, help="number of images")
    parser.add_argument("--source", choices=("blocky", "synth", "photos"), default="blocky")
    parser.add_argument("--height", type=int, default=900)
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--downscale", type=int, default=FastSlicConfig().downscale, help="fast-path shrink factor")
    parser.add_argument("--repeat", type=int, default=1, help="time each image this many times, keep the best")
    parser.add_argument("--json", type=Path, default=None, help="also write the summary here")
    parser.add_argument("--check", action="store_true", help="exit 1 unless fast is >= 20x faster at >= quality")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)

    slic = SlicConfig()
    fast = FastSlicConfig(slic=slic, downscale=args.downscale)
    full = FastSlicConfig(slic=slic, downscale=args.downscale, full_resolution_pass=True)
    blocky = FastSlicConfig(slic=slic, downscale=args.downscale, refine=False)
    methods: dict[str, Method] = {
        "skimage_slic": lambda image: slic_reference(image, slic),
        "slic_fast": lambda image: slic_fast(image, fast),
        "slic_fast_full_res": lambda image: slic_fast(image, full),
        "slic_fast_no_refine": lambda image: slic_fast(image, blocky),
    }
    source = {"blocky": blocky_images, "synth": synth_images, "photos": photo_images}[args.source]
    print(f"{args.images} {args.source} images at {args.width}x{args.height}, single thread; SLIC {slic}; "
          f"fast path downscale={args.downscale}; best of {args.repeat} timing(s) per image")
    summary = summarise(run(methods, source(args.images, args.height, args.width), args.repeat), "skimage_slic")

    print(f"\n{'method':20s} {'wall ms':>8s} {'cpu ms':>8s} {'speed-up':>14s} {'BR@2px':>7s} {'ASA':>7s} {'UE':>7s} "
          f"{'segments':>8s} {'bnd dens':>8s} {'EV':>7s}")
    for name, s in summary.items():
        speed = f"{s['speedup']:.1f}x/{s['cpu_speedup']:.1f}x"
        print(f"{name:20s} {s['median_ms']:8.1f} {s['median_cpu_ms']:8.1f} {speed:>14s} {s['boundary_recall']:7.4f} "
              f"{s['asa']:7.4f} {s['undersegmentation']:7.4f} {s['segments']:8.1f} {s['boundary_density']:8.4f} "
              f"{s['explained_variation']:7.4f}")
    ref, new = summary["skimage_slic"], summary["slic_fast"]
    if args.source == "photos":  # no ground truth: explained variation stands in for BR and ASA
        ok = new["cpu_speedup"] >= 20 and new["explained_variation"] >= ref["explained_variation"]
    else:
        ok = new["cpu_speedup"] >= 20 and new["boundary_recall"] >= ref["boundary_recall"] and new["asa"] >= ref["asa"]
    print(f"\nslic_fast vs skimage: {new['speedup']:.1f}x faster (wall), {new['cpu_speedup']:.1f}x (CPU), "
          f"BR {new['boundary_recall'] - ref['boundary_recall']:+.4f}, ASA {new['asa'] - ref['asa']:+.4f}, "
          f"boundary density {new['boundary_density'] - ref['boundary_density']:+.4f}, "
          f"EV {new['explained_variation'] - ref['explained_variation']:+.4f} -> "
          f"{'meets' if ok else 'MISSES'} the >= 20x (CPU) at >= {'EV' if args.source == 'photos' else 'BR and ASA'} target")
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=2))
    return 0 if ok or not args.check else 1


if __name__ == "__main__":
    sys.exit(main())
