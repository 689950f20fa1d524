"""Two gloo processes under torchrun: disjoint data per rank, identical weights at the end."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import torch

from tests.trainer.pretrain.pretrain_helpers import TINY, states_close

WORKER = Path(__file__).with_name("ddp_worker.py")
REPO = Path(__file__).resolve().parents[3]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_two_ranks_split_the_data_and_end_with_identical_weights(semantic_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    overrides = [*TINY, "optim.epochs=2", "run.record_samples=true", "loss.negatives=gathered",
                 "run.checkpoint_every=4"]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_addr=127.0.0.1",
           f"--master_port={free_port()}", str(WORKER), str(semantic_data), str(run), *overrides]
    path = str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]

    # 12 samples, 2 ranks, batch 2: 3 steps per epoch; each epoch the ranks see disjoint halves.
    seen: dict[tuple[int, int], list[str]] = defaultdict(list)
    for rank in (0, 1):
        for line in (run / "samples" / f"rank-{rank}.txt").read_text().splitlines():
            epoch, token = line.split()
            seen[(rank, int(epoch))].append(token)
    for epoch in (0, 1):
        a, b = set(seen[(0, epoch)]), set(seen[(1, epoch)])
        assert len(a) == len(b) == 6 and not a & b and len(a | b) == 12

    ranks = [torch.load(run / f"rank-{r}-params.pt", weights_only=True) for r in (0, 1)]
    assert ranks[0]["steps"] == ranks[1]["steps"] == 6
    assert states_close(ranks[0]["params"], ranks[1]["params"]) == []
    # Only rank 0 writes the run's files.
    assert (run / "backbone.pt").is_file() and len((run / "metrics.csv").read_text().splitlines()) == 7
