"""Run under torchrun by test_distributed.py: pretrain, then save this rank's final parameters.

Usage: python -m torch.distributed.run --nproc_per_node=2 ddp_worker.py DATA RUN [key=value ...]
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import torch

torch.set_num_threads(1)

from superflow.schemas.config import resolve_config  # noqa: E402
from superflow.trainer.pretrain.loop import pretrain  # noqa: E402
from superflow.trainer.settings import PretrainConfig  # noqa: E402


def main() -> None:
    data, run, *overrides = sys.argv[1:]
    result = pretrain(resolve_config(PretrainConfig, None, overrides), data, run)
    rank = int(os.environ["RANK"])
    params = {name: p.detach().cpu() for name, p in result.model.named_parameters()}
    torch.save({"params": params, "steps": result.steps}, Path(run) / f"rank-{rank}-params.pt")


if __name__ == "__main__":
    main()
