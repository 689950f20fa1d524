"""Sparse convs against dense conv3d / conv_transpose3d on tiny random grids (float64)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse.functional import downsample_conv3d, sparse_cat, submanifold_conv3d, upsample_conv3d
from superflow.trainer.sparse.tensor import SparseTensor

torch.set_num_threads(1)

GRID = (6, 8, 4)  # even sizes: the stride-2 dense reference needs an even origin and extent
SHIFT = torch.tensor([-10, 4, -6])  # even, so parities (and floor(c / 2) up to a shift) are preserved


def random_sites(generator: torch.Generator, grid: tuple[int, int, int], batch: int, density: float) -> torch.Tensor:
    """(N, 4) int64 unique active (b, x, y, z) in ``[0, grid)``."""
    mask = torch.rand((batch, *grid), generator=generator) < density
    return mask.nonzero()


def densify(coords: torch.Tensor, feats: torch.Tensor, batch: int, grid: tuple[int, int, int]) -> torch.Tensor:
    """(B, C, X, Y, Z) dense grid with ``feats`` at ``coords`` and zeros elsewhere (differentiable)."""
    dense = feats.new_zeros((batch, *grid, feats.shape[1]))
    dense = dense.index_put((coords[:, 0], coords[:, 1], coords[:, 2], coords[:, 3]), feats)
    return dense.permute(0, 4, 1, 2, 3)


def read_sites(dense: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """(N, C) values of a (B, C, X, Y, Z) grid at ``coords``."""
    return dense.permute(0, 2, 3, 4, 1)[coords[:, 0], coords[:, 1], coords[:, 2], coords[:, 3]]


def shifted(coords: torch.Tensor) -> torch.Tensor:
    out = coords.clone()
    out[:, 1:] += SHIFT
    return out


@pytest.mark.parametrize("kernel_size", [1, 3, 5])
def test_submanifold_matches_dense_conv3d_forward_and_backward(kernel_size: int) -> None:
    gen = torch.Generator().manual_seed(kernel_size)
    coords = random_sites(gen, GRID, batch=2, density=0.35)
    feats = torch.randn((coords.shape[0], 3), generator=gen, dtype=torch.float64, requires_grad=True)
    w_dense = torch.randn((4, 3, kernel_size, kernel_size, kernel_size), generator=gen, dtype=torch.float64)
    w_dense.requires_grad_(True)
    w_sparse = w_dense.detach().flatten(2).permute(2, 1, 0).contiguous().requires_grad_(True)
    probe = torch.randn((coords.shape[0], 4), generator=gen, dtype=torch.float64)

    out = submanifold_conv3d(SparseTensor(feats, shifted(coords)), w_sparse, kernel_size)
    ref = read_sites(F.conv3d(densify(coords, feats, 2, GRID), w_dense, padding=kernel_size // 2), coords)
    torch.testing.assert_close(out.features, ref)
    assert out.coords.shape == coords.shape and torch.equal(out.coords, shifted(coords))

    g_feat, g_w = torch.autograd.grad((out.features * probe).sum(), (feats, w_sparse))
    r_feat, r_w = torch.autograd.grad((ref * probe).sum(), (feats, w_dense))
    torch.testing.assert_close(g_feat, r_feat)
    torch.testing.assert_close(g_w, r_w.flatten(2).permute(2, 1, 0))


def test_downsample_matches_dense_strided_conv3d() -> None:
    gen = torch.Generator().manual_seed(7)
    coords = random_sites(gen, GRID, batch=2, density=0.3)
    feats = torch.randn((coords.shape[0], 3), generator=gen, dtype=torch.float64, requires_grad=True)
    w_dense = torch.randn((5, 3, 2, 2, 2), generator=gen, dtype=torch.float64, requires_grad=True)
    w_sparse = w_dense.detach().flatten(2).permute(2, 1, 0).contiguous().requires_grad_(True)

    out = downsample_conv3d(SparseTensor(feats, shifted(coords), stride=2), w_sparse)
    assert out.stride == 4
    coarse = out.coords.clone()
    coarse[:, 1:] -= SHIFT // 2
    dense_out = F.conv3d(densify(coords, feats, 2, GRID), w_dense, stride=2)
    ref = read_sites(dense_out, coarse)
    torch.testing.assert_close(out.features, ref)
    # The coarse set is exactly the cells with an active child: the dense result is zero elsewhere.
    parents = torch.unique(torch.cat([coords[:, :1], coords[:, 1:] // 2], 1), dim=0)
    assert torch.equal(torch.unique(coarse, dim=0), parents)
    assert int((dense_out.abs().sum(1) > 0).sum()) <= parents.shape[0]

    probe = torch.randn(ref.shape, generator=gen, dtype=torch.float64)
    g_feat, g_w = torch.autograd.grad((out.features * probe).sum(), (feats, w_sparse))
    r_feat, r_w = torch.autograd.grad((ref * probe).sum(), (feats, w_dense))
    torch.testing.assert_close(g_feat, r_feat)
    torch.testing.assert_close(g_w, r_w.flatten(2).permute(2, 1, 0))


def test_upsample_matches_dense_conv_transpose3d_on_arbitrary_target() -> None:
    gen = torch.Generator().manual_seed(11)
    coarse_grid = tuple(g // 2 for g in GRID)
    coarse = random_sites(gen, coarse_grid, batch=2, density=0.5)
    fine = random_sites(gen, GRID, batch=2, density=0.4)
    feats = torch.randn((coarse.shape[0], 3), generator=gen, dtype=torch.float64, requires_grad=True)
    w_dense = torch.randn((3, 4, 2, 2, 2), generator=gen, dtype=torch.float64, requires_grad=True)
    w_sparse = w_dense.detach().flatten(2).permute(2, 0, 1).contiguous().requires_grad_(True)

    coarse_shifted = coarse.clone()
    coarse_shifted[:, 1:] += SHIFT // 2
    target = SparseTensor(torch.zeros((fine.shape[0], 1), dtype=torch.float64), shifted(fine), stride=1)
    out = upsample_conv3d(SparseTensor(feats, coarse_shifted, stride=2), w_sparse, target)
    ref = read_sites(F.conv_transpose3d(densify(coarse, feats, 2, coarse_grid), w_dense, stride=2), fine)
    torch.testing.assert_close(out.features, ref)
    assert out.coords is target.coords

    probe = torch.randn(ref.shape, generator=gen, dtype=torch.float64)
    g_feat, g_w = torch.autograd.grad((out.features * probe).sum(), (feats, w_sparse))
    r_feat, r_w = torch.autograd.grad((ref * probe).sum(), (feats, w_dense))
    torch.testing.assert_close(g_feat, r_feat)
    torch.testing.assert_close(g_w, r_w.flatten(2).permute(2, 0, 1))


def test_upsample_reuses_the_downsample_map_and_agrees_with_a_fresh_search() -> None:
    gen = torch.Generator().manual_seed(3)
    coords = shifted(random_sites(gen, GRID, batch=3, density=0.3))
    x = SparseTensor(torch.randn((coords.shape[0], 2), generator=gen, dtype=torch.float64), coords)
    down = downsample_conv3d(x, torch.randn((8, 2, 3), generator=gen, dtype=torch.float64))
    w_up = torch.randn((8, 3, 2), generator=gen, dtype=torch.float64)
    cached = upsample_conv3d(down, w_up, x)
    fresh_target = SparseTensor(x.features, coords.clone())  # new cache: forces the searchsorted path
    fresh = upsample_conv3d(SparseTensor(down.features, down.coords.clone(), stride=2), w_up, fresh_target)
    torch.testing.assert_close(cached.features, fresh.features)


def test_kernel_maps_are_cached_per_coordinate_set() -> None:
    coords = random_sites(torch.Generator().manual_seed(0), GRID, batch=1, density=0.3)
    x = SparseTensor(torch.ones((coords.shape[0], 1)), coords)
    y = submanifold_conv3d(x, torch.ones((27, 1, 1)))
    submanifold_conv3d(y, torch.ones((27, 1, 1)))
    assert y.cache is x.cache and len(x.cache) == 1


def test_single_voxel_sees_only_the_centre_tap() -> None:
    x = SparseTensor(torch.tensor([[2.0]]), torch.tensor([[0, 5, -3, 7]], dtype=torch.int32))
    weight = torch.arange(27, dtype=torch.float32).reshape(27, 1, 1)
    assert submanifold_conv3d(x, weight).features.item() == pytest.approx(2.0 * 13)


def test_samples_in_a_batch_do_not_mix() -> None:
    coords = torch.tensor([[0, 0, 0, 0], [1, 1, 0, 0]])
    x = SparseTensor(torch.tensor([[1.0], [10.0]]), coords)
    out = submanifold_conv3d(x, torch.ones((27, 1, 1)))
    torch.testing.assert_close(out.features, torch.tensor([[1.0], [10.0]]))


def test_duplicate_coordinates_are_rejected() -> None:
    x = SparseTensor(torch.ones((2, 1)), torch.tensor([[0, 1, 2, 3], [0, 1, 2, 3]]))
    with pytest.raises(TrainerError, match="duplicate"):
        submanifold_conv3d(x, torch.ones((27, 1, 1)))


def test_out_of_range_coordinates_are_rejected() -> None:
    x = SparseTensor(torch.ones((1, 1)), torch.tensor([[0, 40000, 0, 0]]))
    with pytest.raises(TrainerError, match="coarser voxel size"):
        submanifold_conv3d(x, torch.ones((27, 1, 1)))


def test_upsample_to_the_wrong_level_is_rejected() -> None:
    x = SparseTensor(torch.ones((1, 1)), torch.zeros((1, 4), dtype=torch.int64), stride=4)
    target = SparseTensor(torch.ones((1, 1)), torch.zeros((1, 4), dtype=torch.int64), stride=1)
    with pytest.raises(TrainerError, match="stride"):
        upsample_conv3d(x, torch.ones((8, 1, 1)), target)


def test_sparse_cat_needs_identical_coordinates() -> None:
    a = SparseTensor(torch.ones((1, 2)), torch.zeros((1, 4), dtype=torch.int64))
    b = SparseTensor(torch.ones((1, 3)), torch.ones((1, 4), dtype=torch.int64))
    assert sparse_cat([a, a]).num_channels == 4
    with pytest.raises(TrainerError):
        sparse_cat([a, b])


def test_autocast_bfloat16_runs_forward_and_backward_close_to_float32() -> None:
    gen = torch.Generator().manual_seed(5)
    coords = random_sites(gen, GRID, batch=1, density=0.4)
    feats = torch.randn((coords.shape[0], 8), generator=gen)
    weight = torch.randn((27, 8, 8), generator=gen, requires_grad=True)
    reference = submanifold_conv3d(SparseTensor(feats, coords), weight).features
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = submanifold_conv3d(SparseTensor(feats, coords), weight).features
    assert low.dtype == torch.bfloat16
    low.float().sum().backward()
    assert weight.grad is not None and weight.grad.dtype == torch.float32
    relative = (low.float() - reference).norm() / reference.norm()
    assert relative.item() < 2e-2
