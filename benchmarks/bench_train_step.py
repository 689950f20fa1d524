"""Pretraining step: time breakdown, data-wait share, and peak memory per sample by sweep count.

Two modes (run each on its own; each stays under ~8 minutes on a 2-core CPU with the defaults):

* ``step``: times every phase of the training step (data wait, voxelisation, backbone forward +
  heads, losses, backward, optimizer) with the real loader and 2 workers, and prints the share of
  the step spent waiting for data (target < 5 %). It also times the loader alone, which gives the
  shortest step (on any device) the loader can keep fed.
* ``memory``: one full step at batch 1 for 1, 2, 5 and 7 sweeps in the dense cloud, each in a fresh
  process. On CUDA it reports ``torch.cuda.max_memory_allocated``; on CPU the process's peak RSS
  (``ru_maxrss``) and its rise during the step. The paper's figures (Table of sweeps: 5.7, 5.9, 6.3,
  7.0 GB at batch 1) are GPU memory, so a CPU figure is a proxy for the activation footprint only.

Data: ``--data OUT`` uses a pipeline output; otherwise synthetic shards of nuScenes size are written
to a temporary folder (34,000 points a keyframe, 7 previous sweeps of as many points, 17 semantic
classes, ViT-B features E = 768) with `superflow.synth.semantic_shards`.

On a GPU (``--device cuda``; ``auto`` picks it when present) ``--amp off|auto|bf16|fp16`` runs the
forward under autocast as the trainer does (`trainer.pretrain.build.amp_setup`; ``auto`` is bf16 where
supported, and off on a CPU), and ``step`` also reports the step's peak GPU memory. ``--json FILE``
writes the printed figures to FILE as well (benchmarks/device_check.sh collects them). ``data`` only
writes the synthetic shards to ``--data DIR``, so several runs can share them.

Usage::

    python benchmarks/bench_train_step.py step [--batch 1 --steps 2 --backbone minkunet34]
    python benchmarks/bench_train_step.py memory [--sweeps 1 2 5 7]
    python benchmarks/bench_train_step.py data --data DIR [--samples 48 --points 34000]
    python benchmarks/bench_train_step.py step --device cuda --amp auto --data DIR --json step.json
    python benchmarks/bench_train_step.py step --preset demo --data data/demo/shards --threads 2 --steps 6

``maps`` is the kernel-map building inside the backbone's forward (timed as a no-grad forward on fresh
coordinates minus one on the same coordinates), ``forward`` the rest of the forward with the maps built.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from collections import defaultdict
from pathlib import Path

import torch

from superflow.schemas.config import resolve_config
from superflow.synth.semantic_shards import write_semantic_output
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import describe_data
from superflow.trainer.demo import PRETRAIN as DEMO_PRETRAIN
from superflow.trainer.pretrain.build import (
    Amp, amp_setup, build_model, build_optimizer, build_scheduler, resolve_for_data,
)
from superflow.trainer.pretrain.step import backward, step_objectives, update
from superflow.trainer.settings import PretrainConfig
from superflow.trainer.sparse.tensor import SparseTensor

# --clock: wall seconds, or this process's CPU seconds (at --threads 1 the figure a loaded machine
# disturbs least).
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


PAPER_GB = {1: 5.7, 2: 5.9, 5: 6.3, 7: 7.0}
PHASES = ("data_wait", "voxelise", "maps", "forward", "losses", "backward", "optimizer")


def synthetic_data(root: Path, samples: int, points: int) -> Path:
    """nuScenes-sized semantic shards: 8 samples a shard (a scene chunk), 7 sweeps, K = 17, E = 768."""
    shards = max(1, math.ceil(samples / 8))
    return write_semantic_output(root, seed=0, shards=shards, samples_per_shard=8, points_per_sample=points,
                                 sweeps=7, num_classes=17, feature_dim=768)


def make_config(args: argparse.Namespace, sweeps: int, batch: int, workers: int) -> PretrainConfig:
    if args.preset == "demo":  # the demo's pretraining exactly (its batch, loader and objectives)
        config = resolve_config(PretrainConfig, None, (*DEMO_PRETRAIN, f"run.device={args.device}"))
        return resolve_for_data(config, describe_data(args.data))
    return resolve_config(PretrainConfig, None, [
        f"model.backbone={args.backbone}", f"model.width_scale={args.width_scale}", f"data.batch_size={batch}",
        f"data.num_workers={workers}", f"data.max_dense_sweeps={sweeps}", "data.shuffle_buffer=0",
        f"run.device={args.device}", "loss.itl=true", "loss.ctl=true",  # all four terms, as measured before "auto"
    ])


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def amp_name(amp: Amp) -> str:
    return "off" if amp.dtype is None else str(amp.dtype).removeprefix("torch.")


def timed_steps(
    config: PretrainConfig, data: Path, device: torch.device, steps: int, warmup: int, amp: Amp,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, list[float]]:
    """Per-phase seconds of ``steps`` training steps after ``warmup`` untimed ones.

    The phases are `pretrain.step.train_step`'s own: the model's forward in its three parts, then
    `step_objectives`, `backward` and `update`, the functions the training step calls.
    """
    model = build_model(config, describe_data(data)).to(device)
    optimizer = build_optimizer(model, config.optim)
    scheduler = build_scheduler(optimizer, config.optim, total_steps=10_000)
    loader = build_loader(data, config.data, seed=0)
    times: dict[str, list[float]] = defaultdict(list)
    batches, epoch = iter(loader), 0
    for i in range(warmup + steps):
        marks = [clock()]
        try:
            batch = next(batches)
        except StopIteration:
            epoch += 1
            loader.dataset.set_epoch(epoch)
            batches = iter(loader)
            batch = next(batches)
        batch = batch.to(device)
        sync(device)
        marks.append(clock())
        with amp.autocast():
            clouds = model.clouds(batch)
            vox = model.voxelize(clouds)
        sync(device)
        marks.append(clock())
        sparse = vox.to_sparse()
        marks.append(marks[-1] + map_seconds(model, sparse, device, amp, clock))
        start = clock()
        with amp.autocast():  # the training forward, on the maps built above
            embeddings = model.embed(batch, clouds, model.backbone.point_features(sparse, vox.inverse))
        sync(device)
        marks.append(marks[-1] + clock() - start)
        start = clock()
        terms = step_objectives(embeddings, batch, config.loss)
        sync(device)
        marks.append(marks[-1] + clock() - start)
        start = clock()
        backward(terms.total, optimizer, amp)
        sync(device)
        marks.append(marks[-1] + clock() - start)
        start = clock()
        update(model, optimizer, scheduler, amp, grad_clip_norm=config.optim.grad_clip_norm, step=i + 1, terms=terms)
        sync(device)
        marks.append(marks[-1] + clock() - start)
        if i >= warmup:
            for name, start, stop in zip(PHASES, marks, marks[1:]):
                times[name].append(stop - start)
            times["voxels"].append(float(vox.coords.shape[0]))
            times["points"].append(float(sum(int(c.xyz.shape[0]) for c in clouds)))
    return times


def map_seconds(model: torch.nn.Module, sparse: SparseTensor, device: torch.device, amp: Amp,
                clock: Callable[[], float] = time.perf_counter) -> float:
    """Seconds the backbone spends building the kernel maps of ``sparse`` (which then stay cached on it).

    Maps are built inside the first forward on a coordinate set: a no-grad forward on fresh coordinates
    (maps and arithmetic) minus a second one on the same coordinates (arithmetic alone).
    """
    passes = []
    for _ in range(2):
        start = clock()
        with torch.no_grad(), amp.autocast():
            model.backbone(sparse)
        sync(device)
        passes.append(clock() - start)
    return max(passes[0] - passes[1], 0.0)


def loader_rate(config: PretrainConfig, data: Path, batches: int) -> float:
    """Samples per second the loader alone delivers (no training step in between)."""
    loader = build_loader(data, config.data, seed=1)
    it = iter(loader)
    next(it)  # worker start-up is paid once per epoch, not per step
    start, n = time.perf_counter(), 0
    for _ in range(batches):
        try:
            n += len(next(it).current.sample_tokens)
        except StopIteration:
            break
    return n / max(time.perf_counter() - start, 1e-9)


def run_step_mode(args: argparse.Namespace, data: Path, device: torch.device) -> dict[str, object]:
    config = make_config(args, args.dense_sweeps, args.batch, args.workers)
    amp = amp_setup(args.amp, device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times = timed_steps(config, data, device, args.steps, args.warmup, amp, CLOCKS[args.clock])
    total = [sum(times[p][i] for p in PHASES) for i in range(args.steps)]
    step_s = sum(total) / len(total)
    print(f"\nstep breakdown: {args.backbone} x{args.width_scale}, batch {args.batch}, {args.dense_sweeps} sweeps dense, "
          f"{args.workers} loader workers, {device}, amp {amp_name(amp)}, {torch.get_num_threads()} torch thread(s), "
          f"{args.steps} timed steps, {args.clock} clock")
    print(f"  points per step {sum(times['points']) / args.steps:,.0f}, voxels {sum(times['voxels']) / args.steps:,.0f}")
    for phase in PHASES:
        mean = sum(times[phase]) / args.steps
        print(f"  {phase:<10} {1000 * mean:10.1f} ms  {100 * mean / step_s:5.1f} %")
    print(f"  {'step':<10} {1000 * step_s:10.1f} ms  ({args.batch / step_s:.2f} samples/s)")
    share = sum(times["data_wait"]) / sum(total)
    print(f"  data-wait share {100 * share:.1f} % (target < 5 %): {'ok' if share < 0.05 else 'ABOVE TARGET'}")
    rate = loader_rate(config, data, batches=max(2, args.steps))
    print(f"  loader alone: {rate:.1f} samples/s with {args.workers} workers -> keeps a step of >= "
          f"{1000 * args.batch / rate:.0f} ms fed at batch {args.batch} (>= {1000 * 4 / rate:.0f} ms at batch 4)")
    out: dict[str, object] = {
        "mode": "step", "device": device_name(device), "backbone": args.backbone, "width_scale": args.width_scale,
        "batch": args.batch, "dense_sweeps": args.dense_sweeps, "workers": args.workers, "amp": amp_name(amp),
        "amp_requested": args.amp, "timed_steps": args.steps, "step_ms": 1000 * step_s, "steps_per_s": 1 / step_s,
        "samples_per_s": args.batch / step_s, "data_wait_share": share, "loader_samples_per_s": rate,
        "points_per_step": sum(times["points"]) / args.steps, "voxels_per_step": sum(times["voxels"]) / args.steps,
        "phases_ms": {p: 1000 * sum(times[p]) / args.steps for p in PHASES},
    }
    if device.type == "cuda":
        out["cuda_peak_gb"] = torch.cuda.max_memory_allocated(device) / 2**30
        print(f"  peak GPU memory (max_memory_allocated) {out['cuda_peak_gb']:.2f} GB")
    return out


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{device} ({torch.cuda.get_device_name(device)})"
    return str(device)


def memory_one(args: argparse.Namespace, data: Path, device: torch.device) -> dict[str, float]:
    """One step at batch 1 in this process; the caller runs this in a fresh process per sweep count."""
    config = make_config(args, args.one, 1, 0)
    model = build_model(config, describe_data(data)).to(device)
    optimizer = build_optimizer(model, config.optim)
    amp = amp_setup(args.amp, device)
    batch = next(iter(build_loader(data, config.data, seed=0))).to(device)
    before = _rss_mb()
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    with amp.autocast():
        clouds = model.clouds(batch)
        vox = model.voxelize(clouds)
        embeddings = model.embed(batch, clouds, model.point_features(vox))
    terms = step_objectives(embeddings, batch, config.loss)
    backward(terms.total, optimizer, amp)
    update(model, optimizer, build_scheduler(optimizer, config.optim, total_steps=10), amp,
           grad_clip_norm=config.optim.grad_clip_norm, step=1, terms=terms)
    sync(device)
    out = {"sweeps": args.one, "dense_points": float(clouds[-1].xyz.shape[0]), "voxels": float(vox.coords.shape[0]),
           "rss_before_mb": before,
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    if device.type == "cuda":
        out["cuda_peak_mb"] = torch.cuda.max_memory_allocated(device) / 2**20
    return out


def run_memory_mode(args: argparse.Namespace, data: Path) -> dict[str, object]:
    rows, failed = [], {}
    for sweeps in args.sweeps:
        cmd = [sys.executable, __file__, "memory", "--data", str(data), "--one", str(sweeps), "--backbone", args.backbone,
               "--width-scale", str(args.width_scale), "--device", args.device, "--threads", str(args.threads),
               "--amp", args.amp]
        try:  # one sweep count failing (out of memory, a timeout) must not lose the others
            done = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=args.child_timeout)
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
            tail = (exc.stderr or "").strip().splitlines()[-1:] if isinstance(exc.stderr, str) else []
            failed[str(sweeps)] = f"{type(exc).__name__}: {' '.join(tail)}"[:300]
            print(f"  sweeps {sweeps}: FAILED {failed[str(sweeps)]}")
    cuda = bool(rows) and "cuda_peak_mb" in rows[0]
    where = "CUDA max_memory_allocated" if cuda else "CPU peak RSS (whole process; the paper measured GPU memory)"
    print(f"\npeak memory at batch 1, {args.backbone} x{args.width_scale}, amp {args.amp}: {where}")
    print(f"  {'sweeps':>6} {'dense pts':>10} {'voxels':>8} {'peak':>10} {'step rise':>10} {'paper (GPU)':>12}")
    for r in rows:
        peak = r.get("cuda_peak_mb", r["peak_rss_mb"])
        rise = r["peak_rss_mb"] - r["rss_before_mb"]
        r["peak_gb"], r["paper_gb"] = peak / 1024, PAPER_GB.get(r["sweeps"])
        print(f"  {r['sweeps']:>6} {r['dense_points']:>10,.0f} {r['voxels']:>8,.0f} {peak / 1024:>8.2f} GB {rise / 1024:>8.2f} GB "
              f"{PAPER_GB.get(r['sweeps'], float('nan')):>10.1f} GB")
    return {"mode": "memory", "device": args.device, "backbone": args.backbone, "width_scale": args.width_scale,
            "amp": args.amp, "measure": where, "rows": rows, "failed": failed}


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("step", "memory", "data"))
    parser.add_argument("--data", type=Path, default=None, help="pipeline output folder (default: synthetic shards)")
    parser.add_argument("--preset", choices=("none", "demo"), default="none",
                        help="demo: `make demo`'s pretraining config (needs --data, e.g. data/demo/shards); "
                             "--backbone, --batch, --workers and --dense-sweeps are then the demo's")
    parser.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                        help="phase times in wall seconds, or in CPU seconds of this process (a CPU run at "
                             "--threads 1 on a shared machine)")
    parser.add_argument("--backbone", default="minkunet34")
    parser.add_argument("--width-scale", type=float, default=1.0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads of the training process")
    parser.add_argument("--batch", type=int, default=None, help="default: 4 on CUDA, 1 on CPU")
    parser.add_argument("--steps", type=int, default=None, help="timed steps (default: 10 on CUDA, 2 on CPU)")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--points", type=int, default=34_000, help="synthetic keyframe points (and per sweep)")
    parser.add_argument("--dense-sweeps", type=int, default=2, help="sweeps in the dense cloud for `step`")
    parser.add_argument("--sweeps", type=int, nargs="+", default=[1, 2, 5, 7], help="sweep counts for `memory`")
    parser.add_argument("--amp", default="off", choices=("off", "auto", "bf16", "fp16"), help="optim.amp of the step")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    parser.add_argument("--samples", type=int, default=None, help="synthetic samples to write (default: what the steps use)")
    parser.add_argument("--child-timeout", type=float, default=300.0, help="seconds per sweep count in `memory`")
    parser.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)  # child of `memory`
    args = parser.parse_args()
    if args.preset == "demo":
        if args.data is None or args.mode != "step":
            parser.error("--preset demo times `step` on the demo's shards: pass --data DEMO_DIR/shards")
        demo = resolve_config(PretrainConfig, None, DEMO_PRETRAIN)
        args.backbone, args.width_scale = demo.model.backbone, demo.model.width_scale
        args.batch, args.workers, args.dense_sweeps = demo.data.batch_size, demo.data.num_workers, demo.data.max_dense_sweeps
    torch.set_num_threads(args.threads)
    cuda = args.device.startswith("cuda") or (args.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if cuda else "cpu")
    args.batch = args.batch or (4 if cuda else 1)
    args.steps = args.steps or (10 if cuda else 2)
    samples = args.samples or max(8, args.batch * (args.steps + args.warmup + 2))
    if args.mode == "data":
        if args.data is None:
            parser.error("`data` needs --data DIR, the folder to write")
        start = time.perf_counter()
        synthetic_data(args.data, samples, args.points)
        print(f"wrote {samples} synthetic samples of {args.points} points x 8 scans to {args.data} in "
              f"{time.perf_counter() - start:.1f} s")
        return
    with tempfile.TemporaryDirectory(prefix="bench_train_step_") as tmp:
        data = args.data
        if data is None:
            data = synthetic_data(Path(tmp) / "out", samples, args.points)
        if args.one is not None:
            print(json.dumps(memory_one(args, data, device)))
            return
        result = run_step_mode(args, data, device) if args.mode == "step" else run_memory_mode(args, data)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
