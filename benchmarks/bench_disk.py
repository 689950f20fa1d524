"""Benchmark: the work folder's disk use during a pipeline run, intermediates kept against released.

World: the `make demo` world by default (`superflow.synth` defaults: 2 scenes x 40 keyframes, six
640x360 cameras, 1152 azimuth steps), generated once into `--world` and reused. The pipeline runs as the
demo does (`--dataset synthetic`, `superpixels.backend=synthetic_gt`, the processes scheduler with
`--workers` workers), into a fresh output folder, once per mode: `release` is the default (each unit's
intermediates released once every stage reading them is done, the work store's arrays Blosc-compressed),
`keep` keeps the intermediates (`keep_intermediates`), and a `-raw` suffix writes raw `.npy` members
(`RunOptions.compress=False`: what every run wrote before compression). With `--repeat N` the modes
run N times, interleaved, and the medians are printed (the ratios to the first mode's wall time and
summed task time are the figures to read on a loaded machine).

While a run goes, a thread sums the sizes of the regular files under OUT/work every `--poll-s` seconds
(hidden temporaries included: they take disk too); the peak is its largest sum, and the last poll after
the run ends gives the final size. Printed per mode, per sample of the run: the peak and final work
folder, the shards (OUT/shards at the end), and the peak work folder over the shards. A unit per scene
(`units.max_samples=40`, the default) puts every unit in flight at once on two workers: the worst case;
`--unit-samples 10` is closer to a full dataset, where units far outnumber workers.

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_disk.py [--world /tmp/superflow_demo_world]
        [--keyframes 40] [--scenes 2] [--unit-samples 40] [--workers 2] [--poll-s 0.2]
        [--modes keep-raw,release-raw,release] [--repeat 1]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from superflow.pipeline.dag import RunOptions  # noqa: E402
from superflow.pipeline.run.clean_work import folder_bytes  # noqa: E402
from superflow.pipeline.run.preprocess import run_preprocess  # noqa: E402
from superflow.pipeline.run.settings import PipelineConfig  # noqa: E402
from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.synth.config import SynthConfig  # noqa: E402
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402

MIB = 2**20


class FolderPeak:
    """Polls a folder's size from a thread: `peak` (bytes) and `last` once stopped."""

    def __init__(self, folder: Path, every_s: float) -> None:
        self.folder, self.every_s = folder, every_s
        self.peak = self.last = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _poll(self) -> None:
        while True:
            try:
                self.last = folder_bytes(self.folder)
            except FileNotFoundError:  # a file renamed or deleted under the walk: poll again
                continue
            self.peak = max(self.peak, self.last)
            if self._stop.wait(self.every_s):
                break
        self.last = folder_bytes(self.folder)

    def __enter__(self) -> FolderPeak:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run_mode(world: SynthConfig, out: Path, *, keep: bool, compress: bool, unit_samples: int, workers: int, poll_s: float) -> dict[str, float]:
    """One run into a fresh `out`; its figures in bytes and seconds."""
    shutil.rmtree(out, ignore_errors=True)
    config = resolve_config(PipelineConfig, None, (
        f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={world.out}", f"dataset.version={world.version}",
        "superpixels.backend=synthetic_gt", f"units.max_samples={unit_samples}"))
    options = RunOptions(workers=workers, progress=False, keep_intermediates=keep, compress=compress)
    started = time.perf_counter()
    with FolderPeak(out / "work", poll_s) as peak:
        result = run_preprocess(config, out, options, adapters=ALL_ADAPTERS)
    if not result.summary.ok:
        raise SystemExit(result.summary.format())
    samples = sum(s.samples_ok for s in result.summary.stages if s.stage == "write")
    return {"samples": samples, "peak": peak.peak, "final": peak.last, "shards": folder_bytes(out / "shards"),
            "wall_s": time.perf_counter() - started, "task_s": sum(s.compute_s for s in result.summary.stages)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--world", type=Path, default=Path("/tmp/superflow_demo_world"))
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=40)
    parser.add_argument("--unit-samples", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--poll-s", type=float, default=0.2)
    parser.add_argument("--modes", default="release-raw,release",
                        help="comma-separated: keep | release, each optionally with -raw (uncompressed work store)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per mode, interleaved; medians printed")
    args = parser.parse_args()
    modes = args.modes.split(",")
    bad = [m for m in modes if m.removesuffix("-raw") not in ("keep", "release")]
    if bad:
        parser.error(f"unknown mode(s) {bad}")
    world = SynthConfig(out=args.world, scenes=args.scenes, keyframes=args.keyframes, skip_existing=True)
    generate_world(world)
    print(f"world {args.world}: {args.scenes} scenes x {args.keyframes} keyframes, {world.image_width}x"
          f"{world.image_height}; units of {args.unit_samples} samples, {args.workers} workers; "
          f"{os.cpu_count()} cores (shared)", flush=True)
    scratch = Path(tempfile.mkdtemp(prefix="bench_disk_"))
    try:
        runs: dict[str, list[dict[str, float]]] = {m: [] for m in modes}
        for _ in range(args.repeat):
            for mode in modes:
                runs[mode].append(run_mode(world, scratch / mode, keep=mode.startswith("keep"),
                                           compress=not mode.endswith("-raw"), unit_samples=args.unit_samples,
                                           workers=args.workers, poll_s=args.poll_s))
        print(f"{'mode':11} {'samples':>7} {'peak work':>14} {'final work':>14} {'shards':>14} {'peak/shards':>11} "
              f"{'wall':>7} {'wall/first':>10} {'tasks':>7} {'tasks/first':>11}")
        first = {k: statistics.median(f[k] for f in runs[modes[0]]) for k in ("wall_s", "task_s")}
        for mode in modes:
            f = {k: statistics.median(r[k] for r in runs[mode]) for k in runs[mode][0]}
            n, walls = f["samples"], ", ".join(f"{r['wall_s']:.1f}" for r in runs[mode])
            print(f"{mode:11} {n:7.0f} {f['peak'] / n / MIB:8.2f} MiB/s {f['final'] / n / MIB:8.2f} MiB/s "
                  f"{f['shards'] / n / MIB:8.2f} MiB/s {f['peak'] / f['shards']:11.2f} {f['wall_s']:6.1f}s "
                  f"{f['wall_s'] / first['wall_s']:10.2f} {f['task_s']:6.1f}s {f['task_s'] / first['task_s']:11.2f}", flush=True)
            print(f"{'':11} {'':7} {f['peak'] / MIB:10.1f} MiB {f['final'] / MIB:10.1f} MiB {f['shards'] / MIB:10.1f} MiB "
                  f"(totals; walls {walls} s)", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
