"""Linear probing after pretraining on each superpixel backend, on one small synthetic world.

For every backend in `--backends`: preprocess the same world (`run_preprocess`, demo teacher), then run
the trainer half of `make demo` on the shards (pretrain, linear-probe the pretrained and a random-init
backbone, evaluate with and without temporal voting). Class-agnostic backends (slic, slic_fast) cannot
feed the temporal objectives, so their pretraining runs with `loss.itl=false loss.ctl=false` (the
dense-to-sparse and spatial terms stay on). Prints one line per backend and the time each took.

A small world and a few epochs: the figures compare backends under one budget on a 2-core CPU, they
are not paper results (the teacher is the random-init demo CNN).

Usage:
    .venv/bin/python benchmarks/compare_superpixels_lp.py [--workdir /tmp/superflow_lp_compare]
        [--keyframes 16] [--image-size 640x360] [--azimuth-steps 576] [--pretrain-epochs 5]
        [--probe-epochs 50] [--backends synthetic_gt,feature_clusters,slic_fast]
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.synth.config import SynthConfig, parse_image_size
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC
from superflow.synth.generate import generate_world
from superflow.schemas.config import resolve_config
from superflow.trainer.demo import DemoSettings, run_trainer_demo

CLASS_AGNOSTIC = ("slic", "slic_fast")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/superflow_lp_compare"))
    parser.add_argument("--keyframes", type=int, default=16)
    parser.add_argument("--image-size", default="640x360")
    parser.add_argument("--azimuth-steps", type=int, default=576)
    parser.add_argument("--pretrain-epochs", type=int, default=5)
    parser.add_argument("--probe-epochs", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backends", default="synthetic_gt,feature_clusters,slic_fast")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    width, height = parse_image_size(args.image_size)
    world = args.workdir / "world"
    synth = SynthConfig(out=world, keyframes=args.keyframes, image_width=width, image_height=height,
                        azimuth_steps=args.azimuth_steps, skip_existing=True)
    generate_world(synth)
    print(f"world: {synth.scenes} scenes x {args.keyframes} keyframes, {width}x{height}, "
          f"{args.azimuth_steps} azimuth steps; pretrain {args.pretrain_epochs} epochs, probe {args.probe_epochs}")
    lines = []
    for backend in args.backends.split(","):
        tic = time.perf_counter()
        config = resolve_config(PipelineConfig, None, (f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={world}",
                                                       f"dataset.version={synth.version}", f"superpixels.backend={backend}"))
        shards = args.workdir / backend / "shards"
        result = run_preprocess(config, shards, RunOptions(workers=args.workers, progress=False), adapters=ALL_ADAPTERS)
        if not result.summary.ok:
            raise SystemExit(f"{backend}: preprocessing quarantined samples:\n{result.summary.format()}")
        pipeline_s = time.perf_counter() - tic
        overrides = ("loss.itl=false", "loss.ctl=false") if backend in CLASS_AGNOSTIC else ()
        settings = DemoSettings(pretrain_epochs=args.pretrain_epochs, probe_epochs=args.probe_epochs,
                                pretrain_overrides=overrides, progress=False)
        demo = run_trainer_demo(shards, args.workdir / backend / "trainer", settings, fresh=True)
        line = (f"{backend:17s} LP mIoU pretrained {100 * demo.pretrained.miou:5.2f} / {100 * demo.pretrained.voted_miou:5.2f}"
                f"  random init {100 * demo.random.miou:5.2f} / {100 * demo.random.voted_miou:5.2f}"
                f"  (without / with voting; {'no ITL/CTL' if overrides else 'all four objectives'}; "
                f"pipeline {pipeline_s:.0f} s, trainer {sum(demo.seconds.values()):.0f} s)")
        print(line, flush=True)
        lines.append(line)
    print("\n".join(["", *lines]))


if __name__ == "__main__":
    main()
