"""A one-process NCCL group: the collectives of the gathered negatives, and one DDP step on the GPU."""

from __future__ import annotations

import copy
import socket
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import describe_data
from superflow.trainer.losses import _gather_keys, contrastive_loss
from superflow.trainer.pretrain.build import build_model, build_optimizer, build_scheduler, resolve_for_data
from superflow.trainer.pretrain.checkpoint import seed_everything
from superflow.trainer.pretrain.distributed import DistContext
from superflow.trainer.pretrain.step import train_step
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA, stand_in_amp
from tests.trainer.pretrain.pretrain_helpers import states_close, tiny_config

pytestmark = NEEDS_CUDA


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_one_process_group_collectives_and_a_ddp_step(cuda_semantic_data: Path) -> None:
    backend = "nccl" if DEVICE.type == "cuda" else "gloo"
    if DEVICE.type == "cuda":
        torch.cuda.set_device(0)
    dist.init_process_group(backend, init_method=f"tcp://127.0.0.1:{free_port()}", rank=0, world_size=1)
    try:
        assert dist.get_backend() == backend
        t = torch.arange(4.0, device=DEVICE)
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        assert torch.equal(t.cpu(), torch.arange(4.0))
        gathered: list[object] = [None]
        dist.all_gather_object(gathered, {"rank": 0})
        assert gathered == [{"rank": 0}]

        # The gathered negatives' collective: sizes, padded blocks, the local block swapped back in.
        k = torch.randn((5, 8), device=DEVICE, requires_grad=True)
        keys, start = _gather_keys(k)
        assert start == 0 and torch.equal(keys.detach(), k.detach())
        keys.sum().backward()
        assert k.grad is not None and torch.equal(k.grad.cpu(), torch.ones(5, 8))
        q = torch.nn.functional.normalize(torch.randn((5, 8), device=DEVICE), dim=1)
        valid = torch.tensor([True, True, False, True, True], device=DEVICE)
        local = contrastive_loss(q, k.detach(), valid)
        assert torch.allclose(contrastive_loss(q, k.detach(), valid, gather_negatives=True), local)

        # One step through DistributedDataParallel equals the same step without it (world size 1).
        # Resolved against the data as the loop does (`_set_up`): loss.itl / loss.ctl are "auto" until then.
        summary = describe_data(cuda_semantic_data)
        config = resolve_for_data(tiny_config("loss.negatives=gathered"), summary)
        seed_everything(0)
        model = build_model(config, summary).to(DEVICE)
        plain = copy.deepcopy(model)
        batch = next(iter(build_loader(cuda_semantic_data, config.data, seed=0))).to(DEVICE)
        ctx = DistContext(0, 1, 0, DEVICE, False)
        device_ids = [0] if DEVICE.type == "cuda" else None
        for net, module in ((DistributedDataParallel(model, device_ids=device_ids), model), (plain, plain)):
            optimizer = build_optimizer(module, config.optim)
            scheduler = build_scheduler(optimizer, config.optim, total_steps=10)
            terms = train_step(net, batch, config=config, optimizer=optimizer, scheduler=scheduler,
                               amp=stand_in_amp("off", DEVICE), ctx=ctx, step=1)
            assert torch.isfinite(terms.total)
        assert states_close(model.state_dict(), plain.state_dict(), atol=1e-5) == []
    finally:
        dist.destroy_process_group()
