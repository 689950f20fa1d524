"""Benchmark: the work folder's disk use during a pipeline run, intermediates kept against released.

World: the `make demo` world by default (`superflow.synth` defaults: 2 scenes x 40 keyframes, six
640x360 cameras, 1152 azimuth steps), generated once into `--world` and reused. The pipeline runs as the
demo does (`--dataset synthetic`, `superpixels.backend=synthetic_gt`, the processes scheduler with
`--workers` workers), into a fresh output folder, twice: with `keep_intermediates` (what every run did
before intermediates were released) and with the default (each unit's intermediates released once every
stage reading them is done).

While a run goes, a thread sums the sizes of the regular files under OUT/work every `--poll-s` seconds
(hidden temporaries included: they take disk too); the peak is its largest sum, and the last poll after
the run ends gives the final size. Printed per mode, per sample of the run: the peak and final work
folder, the shards (OUT/shards at the end), and the peak work folder over the shards. A unit per scene
(`units.max_samples=40`, the default) puts every unit in flight at once on two workers: the worst case;
`--unit-samples 10` is closer to a full dataset, where units far outnumber workers.

Usage:
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_disk.py [--world /tmp/superflow_demo_world]
        [--keyframes 40] [--scenes 2] [--unit-samples 40] [--workers 2] [--poll-s 0.2] [--modes keep,release]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import shutil  # noqa: E402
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
            "wall_s": time.perf_counter() - started}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--world", type=Path, default=Path("/tmp/superflow_demo_world"))
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=40)
    parser.add_argument("--unit-samples", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--poll-s", type=float, default=0.2)
    parser.add_argument("--modes", default="keep,release", help="keep | release | release-compress (deflated store)")
    args = parser.parse_args()
    world = SynthConfig(out=args.world, scenes=args.scenes, keyframes=args.keyframes, skip_existing=True)
    generate_world(world)
    print(f"world {args.world}: {args.scenes} scenes x {args.keyframes} keyframes, {world.image_width}x"
          f"{world.image_height}; units of {args.unit_samples} samples, {args.workers} workers; "
          f"{os.cpu_count()} cores (shared)", flush=True)
    scratch = Path(tempfile.mkdtemp(prefix="bench_disk_"))
    try:
        print(f"{'mode':8} {'samples':>7} {'peak work':>14} {'final work':>14} {'shards':>14} {'peak/shards':>11} {'wall':>7}")
        for mode in args.modes.split(","):
            f = run_mode(world, scratch / mode, keep=mode == "keep", compress=mode.endswith("compress"), unit_samples=args.unit_samples,
                         workers=args.workers, poll_s=args.poll_s)
            n = f["samples"]
            print(f"{mode:8} {n:7d} {f['peak'] / n / MIB:8.2f} MiB/s {f['final'] / n / MIB:8.2f} MiB/s "
                  f"{f['shards'] / n / MIB:8.2f} MiB/s {f['peak'] / f['shards']:11.2f} {f['wall_s']:6.0f}s", flush=True)
            print(f"{'':8} {'':7} {f['peak'] / MIB:10.1f} MiB {f['final'] / MIB:10.1f} MiB {f['shards'] / MIB:10.1f} MiB "
                  "(totals)", flush=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
