"""Sparse convolutions on CUDA against the float64 CPU reference: kernel maps, forward, backward, AMP."""

from __future__ import annotations

import pytest
import torch

from superflow.trainer.models import BACKBONES
from superflow.trainer.models.minkunet import MinkUNet
from superflow.trainer.pretrain.model import scaled_architecture
from superflow.trainer.sparse.functional import downsample_conv3d, submanifold_conv3d, upsample_conv3d
from superflow.trainer.sparse.kernel_map import submanifold_map
from superflow.trainer.sparse.tensor import KernelMapCache, SparseTensor
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA

pytestmark = NEEDS_CUDA

GRID = (14, 12, 10)


def sites(seed: int, batch: int = 2, density: float = 0.3) -> torch.Tensor:
    """(N, 4) int64 unique (b, x, y, z), some negative (the key layout's bias is exercised)."""
    gen = torch.Generator().manual_seed(seed)
    coords = (torch.rand((batch, *GRID), generator=gen) < density).nonzero()
    coords[:, 1:] -= torch.tensor([7, 5, 3])
    return coords


def chain(feats: torch.Tensor, coords: torch.Tensor, weights: list[torch.Tensor]) -> torch.Tensor:
    """3x3x3 submanifold -> stride-2 down -> 3x3x3 at stride 2 -> transposed up onto the fine sites."""
    fine = submanifold_conv3d(SparseTensor(feats, coords), weights[0])
    coarse = submanifold_conv3d(downsample_conv3d(fine, weights[1]), weights[2])
    return upsample_conv3d(coarse, weights[3], fine).features


def test_kernel_maps_built_on_cuda_equal_the_cpu_ones() -> None:
    coords = sites(0)
    for kernel_size in (3, 5):
        cpu = submanifold_map(coords, kernel_size, KernelMapCache())
        gpu = submanifold_map(coords.to(DEVICE), kernel_size, KernelMapCache())
        assert gpu.in_idx.device.type == DEVICE.type and (gpu.kernel_ids, gpu.counts) == (cpu.kernel_ids, cpu.counts)
        assert torch.equal(gpu.in_idx.cpu(), cpu.in_idx) and torch.equal(gpu.out_idx.cpu(), cpu.out_idx)


def test_conv_chain_forward_and_backward_on_cuda_match_float64_cpu() -> None:
    coords = sites(1)
    gen = torch.Generator().manual_seed(1)
    shapes = [(27, 5, 8), (8, 8, 12), (27, 12, 12), (8, 12, 6)]
    weights = [torch.randn(s, generator=gen, dtype=torch.float64) / s[0] ** 0.5 for s in shapes]
    feats = torch.randn((coords.shape[0], 5), generator=gen, dtype=torch.float64)
    probe = torch.randn((coords.shape[0], 6), generator=gen, dtype=torch.float64)

    ref_in = [feats.clone().requires_grad_(True), *(w.clone().requires_grad_(True) for w in weights)]
    ref = chain(ref_in[0], coords, ref_in[1:])
    ref_grads = torch.autograd.grad((ref * probe).sum(), ref_in)

    gpu_in = [t.detach().float().to(DEVICE).requires_grad_(True) for t in ref_in]
    out = chain(gpu_in[0], coords.to(DEVICE), gpu_in[1:])
    assert out.device.type == DEVICE.type and out.dtype == torch.float32
    grads = torch.autograd.grad((out * probe.float().to(DEVICE)).sum(), gpu_in)
    torch.testing.assert_close(out.double().cpu(), ref, rtol=1e-4, atol=1e-4)
    for got, want in zip(grads, ref_grads):
        torch.testing.assert_close(got.double().cpu(), want, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_autocast_on_cuda_stays_close_to_float64(dtype: torch.dtype) -> None:
    coords = sites(2).to(DEVICE)
    gen = torch.Generator().manual_seed(2)
    feats = torch.randn((coords.shape[0], 16), generator=gen, dtype=torch.float64)
    weight = torch.randn((27, 16, 16), generator=gen, dtype=torch.float64) / 27**0.5
    ref = submanifold_conv3d(SparseTensor(feats, coords.cpu()), weight).features
    w = weight.float().to(DEVICE).requires_grad_(True)
    with torch.autocast(DEVICE.type, dtype=dtype):
        low = submanifold_conv3d(SparseTensor(feats.float().to(DEVICE), coords), w).features
    assert low.dtype == dtype
    low.float().square().sum().backward()
    assert w.grad is not None and w.grad.dtype == torch.float32 and bool(torch.isfinite(w.grad).all())
    relative = (low.double().cpu() - ref).norm() / ref.norm()
    assert relative.item() < (1e-2 if dtype == torch.bfloat16 else 2e-3)


def test_minkunet_eval_forward_on_cuda_matches_float64_cpu() -> None:
    torch.manual_seed(3)
    model = MinkUNet(scaled_architecture("minkunet18", 0.25), in_channels=2).double().eval()
    assert "minkunet18" in BACKBONES
    coords = sites(3, density=0.4)
    feats = torch.randn((coords.shape[0], 2), dtype=torch.float64)
    with torch.no_grad():
        ref = model(SparseTensor(feats, coords)).features
        out = model.float().to(DEVICE)(SparseTensor(feats.float().to(DEVICE), coords.to(DEVICE))).features
    torch.testing.assert_close(out.double().cpu(), ref, rtol=1e-3, atol=1e-3)
