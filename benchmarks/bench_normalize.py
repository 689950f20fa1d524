"""Benchmark: `loss.normalize=point` (SLidR's order, the default) against `pooled`, by linear probing.

On shards of `superflow-pipeline demo` (semantic superpixels, a last scene that validates), for each
mode and seed: a short pretraining with every objective on (the demo's 1/4-width MinkUNet-18 on 0.2 m
voxels), then a linear probe of the frozen backbone and its mIoU on the validation scene (no voting);
one random-init probe gives the floor. Everything runs on one thread; sizes are small on purpose (the
figure is a sanity check of the two orders on a toy world, not a paper result: the teacher is the
random-init demo CNN).

Usage (make the shards first, ~2 min):
    .venv/bin/superflow-pipeline demo --workdir /tmp/norm/demo --workers 1 --superpixels synthetic_gt \
        --keyframes 16 --azimuth-steps 384 --image-size 320x180
    .venv/bin/python benchmarks/bench_normalize.py --data /tmp/norm/demo/shards --workdir /tmp/norm/runs \
        [--pretrain-epochs 3] [--probe-epochs 30] [--seeds 0 1]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import logging  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.trainer.downstream.config import DownstreamConfig  # noqa: E402
from superflow.trainer.demo import PRETRAIN, PROBE  # noqa: E402
from superflow.trainer.downstream.evaluate import evaluate_model  # noqa: E402
from superflow.trainer.downstream.train import train_downstream  # noqa: E402
from superflow.trainer.pretrain.loop import pretrain  # noqa: E402
from superflow.trainer.settings import PretrainConfig  # noqa: E402

MODES = ("point", "pooled")


def probe(data: Path, run: Path, init: str, epochs: int, seed: int) -> float:
    """Linear-probe mIoU (no voting) of the backbone at `init` ("random" or a backbone.pt)."""
    config = resolve_config(DownstreamConfig, None, (*PROBE, f"optim.epochs={epochs}", "run.progress=false",
                                                     f"run.seed={seed}"))
    trained = train_downstream(config, data, run, mode="linear_probe", init=init)
    return evaluate_model(trained.model_path, data, voting=False).miou


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="shards of `superflow-pipeline demo`")
    parser.add_argument("--workdir", type=Path, required=True, help="runs go here (replaced)")
    parser.add_argument("--pretrain-epochs", type=int, default=3)
    parser.add_argument("--probe-epochs", type=int, default=30)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    shutil.rmtree(args.workdir, ignore_errors=True)
    args.workdir.mkdir(parents=True)
    scores: dict[str, list[float]] = {mode: [] for mode in MODES}
    losses: dict[str, list[float]] = {mode: [] for mode in MODES}
    for seed in args.seeds:
        for mode in MODES:
            tic = time.process_time()
            config = resolve_config(PretrainConfig, None, (*PRETRAIN, f"optim.epochs={args.pretrain_epochs}",
                                                           "run.progress=false", f"run.seed={seed}",
                                                           f"loss.normalize={mode}"))
            result = pretrain(config, args.data, args.workdir / f"{mode}-{seed}")
            miou = probe(args.data, args.workdir / f"lp-{mode}-{seed}", str(result.backbone), args.probe_epochs, seed)
            scores[mode].append(miou)
            losses[mode].append(result.losses["total"])
            print(f"seed {seed} {mode:6s}: {result.steps} steps, last total loss {result.losses['total']:.3f}, "
                  f"linear-probe mIoU {100 * miou:.2f} ({time.process_time() - tic:.0f} s CPU)", flush=True)
    floor = probe(args.data, args.workdir / "lp-random", "random", args.probe_epochs, args.seeds[0])
    print(f"\nlinear probing mIoU (no voting), {args.pretrain_epochs} pretraining epochs, {args.probe_epochs} probe "
          f"epochs, seeds {args.seeds}")
    print(f"{'loss.normalize':16s} {'mean':>7s} {'per seed':>20s} {'last loss':>10s}")
    for mode in MODES:
        per_seed = " ".join(f"{100 * s:.2f}" for s in scores[mode])
        print(f"{mode:16s} {100 * statistics.fmean(scores[mode]):7.2f} {per_seed:>20s} "
              f"{statistics.fmean(losses[mode]):10.3f}")
    print(f"{'random init':16s} {100 * floor:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
