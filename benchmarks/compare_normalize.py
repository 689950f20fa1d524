"""Compare the `loss.normalize` modes by linear probing after a short pretraining, over several seeds.

For each seed: a random-init linear probe (the floor), then for each mode a short pretraining with
every objective on (the demo's 1/4-width MinkUNet-18, here on 0.3 m voxels, one sample a step) and a
linear probe of the frozen backbone, scored on the held-out scene (mIoU, no voting). Prints per mode
the probe mIoU (mean +- sample std over the seeds), the gain over that seed's random-init probe, the
last logged spatial loss, and the norm of each superpoint's mean of unit point embeddings (the
quantity `point_mean` feeds the loss: median [10th, 90th percentile] over the superpoints of the first
step and of the last steps, measured in every mode by a forward hook on the point head).

Without --data the script makes its shards first: a synthetic world of 2 scenes (the second validates)
with semantic superpixels (`superpixels.backend=synthetic_gt`), as the trained-result tests do. The
teacher is the random-init demo CNN and the runs are tiny: a comparison of the orders under one
budget on a 2-core CPU, not a paper result. Everything runs on one thread.

Usage:
    .venv/bin/python benchmarks/compare_normalize.py --workdir /tmp/norm [--data SHARDS] [--keyframes 5]
        [--pretrain-epochs 12] [--probe-epochs 60] [--seeds 0 1 2] [--modes point_mean point_mean_renorm mean_renorm]
        [--pretrain-overrides loss.temperature=0.083]   # extra key=value for every pretraining run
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
from collections import deque  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from torch import Tensor, nn  # noqa: E402

from superflow.pipeline.dag import RunOptions  # noqa: E402
from superflow.pipeline.run.preprocess import run_preprocess  # noqa: E402
from superflow.pipeline.run.settings import PipelineConfig  # noqa: E402
from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.synth.config import SynthConfig  # noqa: E402
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402
from superflow.trainer.downstream.config import DownstreamConfig  # noqa: E402
from superflow.trainer.demo import PRETRAIN, PROBE  # noqa: E402
from superflow.trainer.downstream.evaluate import evaluate_model  # noqa: E402
from superflow.trainer.downstream.train import train_downstream  # noqa: E402
from superflow.trainer.losses import NORMALIZE_MODES, superpoint_pooling  # noqa: E402
from superflow.trainer.pretrain.heads import PointHead  # noqa: E402
from superflow.trainer.pretrain.loop import pretrain  # noqa: E402
from superflow.trainer.settings import LossConfig, PretrainConfig  # noqa: E402

# The trained-result tests' budget: 0.3 m voxels and one sample a step at a higher lr.
SMALL = ("model.voxel_size=0.3", "run.device=cpu")
PRETRAIN_SMALL = (*SMALL, "data.batch_size=1", "optim.lr=0.03")
LAST_CALLS = 32  # point-head calls kept for the "end" norms (4 per step with temporal frames and D2S)


class MeanNorms:
    """Forward hook on every `PointHead`: norms of the per-superpoint means of unit point embeddings."""

    def __init__(self) -> None:
        self.first: Tensor | None = None
        self.last: deque[Tensor] = deque(maxlen=LAST_CALLS)

    def __call__(self, module: nn.Module, args: tuple[Any, ...], output: Any) -> None:
        if not isinstance(module, PointHead):
            return
        features, ids, num = args
        with torch.no_grad():
            unit = F.normalize(module.proj(features.float()).float(), dim=1)
            pooled, counts = superpoint_pooling(unit, ids, int(num))
            norms = pooled[counts > 0].norm(dim=1)
        if self.first is None:
            self.first = norms
        self.last.append(norms)

    def summary(self) -> tuple[str, str, float]:
        """('median [p10, p90]' of the first call, the same of the last calls, the last calls' median)."""
        if self.first is None:
            raise SystemExit("the point head was never called")
        end = torch.cat(list(self.last))
        return _quantiles(self.first), _quantiles(end), float(end.median())


def _quantiles(norms: Tensor) -> str:
    q = torch.quantile(norms, torch.tensor([0.5, 0.1, 0.9]))
    return f"{q[0]:.2f} [{q[1]:.2f}, {q[2]:.2f}]"


def make_shards(workdir: Path, keyframes: int) -> Path:
    """Semantic shards of a 2-scene synthetic world (192x108 images, 2-degree azimuth steps)."""
    world = SynthConfig(out=workdir / "world", scenes=2, keyframes=keyframes, image_width=192, image_height=108,
                        azimuth_steps=180, skip_existing=True)
    generate_world(world)
    config = resolve_config(PipelineConfig, None, (f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={world.out}",
                                                   f"dataset.version={world.version}", "superpixels.backend=synthetic_gt"))
    result = run_preprocess(config, workdir / "shards", RunOptions(scheduler="sync", progress=False),
                            adapters=ALL_ADAPTERS)
    if not result.summary.ok:
        raise SystemExit(f"preprocessing quarantined samples:\n{result.summary.format()}")
    return workdir / "shards"


def probe(data: Path, run: Path, init: str, epochs: int, seed: int) -> float:
    """Linear-probe mIoU (no voting) of the backbone at `init` ("random" or a backbone.pt)."""
    config = resolve_config(DownstreamConfig, None, (*PROBE, *SMALL, f"optim.epochs={epochs}", "run.progress=false",
                                                     f"run.seed={seed}"))
    trained = train_downstream(config, data, run, mode="linear_probe", init=init)
    return evaluate_model(trained.model_path, data, voting=False, sweep=()).miou


def pretrain_and_probe(args: argparse.Namespace, data: Path, mode: str, seed: int) -> dict[str, Any]:
    """One mode and seed: pretrain, probe, and the mean-vector norms seen during pretraining."""
    norms = MeanNorms()
    handle = torch.nn.modules.module.register_module_forward_hook(norms)
    try:
        config = resolve_config(PretrainConfig, None, (*PRETRAIN, *PRETRAIN_SMALL, f"optim.epochs={args.pretrain_epochs}",
                                                       "run.progress=false", f"run.seed={seed}", f"loss.normalize={mode}",
                                                       *args.pretrain_overrides))
        result = pretrain(config, data, args.workdir / f"{mode}-{seed}")
    finally:
        handle.remove()
    miou = probe(data, args.workdir / f"lp-{mode}-{seed}", str(result.backbone), args.probe_epochs, seed)
    first, end, end_median = norms.summary()
    return {"miou": miou, "spatial": result.losses.get("spatial", float("nan")), "total": result.losses["total"],
            "first": first, "end": end, "end_median": end_median, "steps": result.steps}


def _mean_std(values: list[float]) -> str:
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):6.2f} +- {std:4.2f}"


def print_table(args: argparse.Namespace, runs: dict[str, list[dict[str, Any]]], floors: list[float]) -> None:
    """The markdown table of docs/LOSSES.md."""
    print(f"\nlinear-probe mIoU (%, no voting), {args.pretrain_epochs} pretraining epochs, {args.probe_epochs} probe "
          f"epochs, seeds {args.seeds}, extra pretraining overrides {args.pretrain_overrides or 'none'}; "
          "mean +- sample std over the seeds; norms: median [p10, p90] per seed\n")
    print("| `loss.normalize` | probe mIoU (%) | per seed | gain over random init | last spatial loss "
          "| mean-vector norm, step 1 | mean-vector norm, last steps |")
    print("|---|---|---|---|---|---|---|")
    for mode, rows in runs.items():
        scores = [100 * r["miou"] for r in rows]
        gains = [100 * (r["miou"] - f) for r, f in zip(rows, floors)]
        label = f"`{mode}`" + (" (default)" if mode == LossConfig().normalize else "")
        label += "".join(f", `{o}`" for o in args.pretrain_overrides)
        print(f"| {label} | {_mean_std(scores)} | {' / '.join(f'{s:.2f}' for s in scores)} | {_mean_std(gains)} "
              f"| {statistics.fmean(r['spatial'] for r in rows):.3f} | {' / '.join(r['first'] for r in rows)} | "
              f"{' / '.join(r['end'] for r in rows)} |")
    floor = [100 * f for f in floors]
    print(f"| random init | {_mean_std(floor)} | {' / '.join(f'{s:.2f}' for s in floor)} | - | - | - | - |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--workdir", type=Path, required=True, help="shards and runs go here (runs replaced)")
    parser.add_argument("--data", type=Path, default=None, help="existing semantic shards (default: make them)")
    parser.add_argument("--keyframes", type=int, default=5, help="keyframes per scene of the world made without --data")
    parser.add_argument("--pretrain-epochs", type=int, default=12)
    parser.add_argument("--probe-epochs", type=int, default=60)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--modes", nargs="+", default=list(NORMALIZE_MODES), choices=NORMALIZE_MODES)
    parser.add_argument("--pretrain-overrides", nargs="*", default=[], help="extra key=value for every pretraining")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    args.workdir.mkdir(parents=True, exist_ok=True)
    data = args.data or make_shards(args.workdir, args.keyframes)
    for old in args.workdir.glob("*-*"):
        if old.is_dir() and old.name != "world":
            shutil.rmtree(old)
    runs: dict[str, list[dict[str, Any]]] = {mode: [] for mode in args.modes}
    floors: list[float] = []
    for seed in args.seeds:
        tic = time.process_time()
        floors.append(probe(data, args.workdir / f"lp-random-{seed}", "random", args.probe_epochs, seed))
        print(f"seed {seed} random init: linear-probe mIoU {100 * floors[-1]:.2f} "
              f"({time.process_time() - tic:.0f} s CPU)", flush=True)
        for mode in args.modes:
            tic = time.process_time()
            row = pretrain_and_probe(args, data, mode, seed)
            runs[mode].append(row)
            print(f"seed {seed} {mode:17s}: {row['steps']} steps, last spatial loss {row['spatial']:.3f} "
                  f"(total {row['total']:.3f}), mean-vector norm step 1 {row['first']}, last steps {row['end']}; "
                  f"linear-probe mIoU {100 * row['miou']:.2f} ({time.process_time() - tic:.0f} s CPU)", flush=True)
    print_table(args, runs, floors)
    return 0


if __name__ == "__main__":
    sys.exit(main())
