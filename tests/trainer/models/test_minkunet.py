"""MinkUNet: shapes, translation equivariance, locality, and one training step."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.models import BACKBONES, build_backbone
from superflow.trainer.sparse.tensor import SparseTensor
from superflow.trainer.sparse.voxelize import VoxelSpec, voxelize
from tests.trained_checks import TrainedCheck

torch.set_num_threads(1)


def scene(seed: int, batch: int = 2, grid: tuple[int, int, int] = (24, 24, 8), density: float = 0.04) -> SparseTensor:
    """A few hundred random active voxels with 4 random features."""
    gen = torch.Generator().manual_seed(seed)
    coords = (torch.rand((batch, *grid), generator=gen) < density).nonzero()
    coords[:, 1:] -= torch.tensor([12, 12, 4])  # negative coordinates too
    return SparseTensor(torch.randn((coords.shape[0], 4), generator=gen), coords)


def with_coords(x: SparseTensor, coords: torch.Tensor) -> SparseTensor:
    return SparseTensor(x.features, coords)  # fresh kernel-map cache


def settled(name: str, seed: int = 0) -> torch.nn.Module:
    """A backbone in eval mode whose BatchNorm running statistics have seen one batch."""
    torch.manual_seed(seed)
    net = build_backbone(name, in_channels=4)
    with torch.no_grad():
        net.train()(scene(seed + 100))
    return net.eval()


@pytest.mark.parametrize(
    ("name", "width"), [("minkunet18", 96), ("minkunet34", 96), ("minkunet50", 384), ("minkunet101", 384)]
)
def test_output_shapes(name: str, width: int) -> None:
    net = build_backbone(name, in_channels=4)
    x = scene(1)
    out = net(x)
    assert net.out_channels == width
    assert out.features.shape == (x.num_voxels, width)
    assert out.stride == 1 and torch.equal(out.coords, x.coords)


def test_stage_depths_follow_minkowski_engine_examples() -> None:
    assert BACKBONES["minkunet34"].layers == (2, 3, 4, 6, 2, 2, 2, 2)
    assert BACKBONES["minkunet34"].planes == (32, 64, 128, 256, 256, 128, 96, 96)
    net = build_backbone("minkunet34", in_channels=4)
    assert [len(stage) for stage in net.encoder] + [len(stage) for stage in net.decoder] == [2, 3, 4, 6, 2, 2, 2, 2]
    # Pinned from this layout (no head) as a regression guard on the stage widths.
    assert sum(p.numel() for p in net.parameters()) == 37_858_112


def test_final_projection_and_per_point_gather() -> None:
    net = build_backbone("minkunet18", in_channels=1, out_channels=64).eval()
    points = torch.tensor([[0.05, 0.05, 0.05], [0.06, 0.02, 0.01], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    vox = voxelize(points, torch.ones((4, 1)), torch.tensor([0, 3, 4]), VoxelSpec.cubic(0.1))
    per_point = net.point_features(vox.to_sparse(), vox.inverse)
    assert per_point.shape == (4, 64)
    torch.testing.assert_close(per_point[0], per_point[1])  # same voxel, same feature


def test_translation_by_multiples_of_16_is_equivariant() -> None:
    net = settled("minkunet18")
    x = scene(2)
    shifted = x.coords.clone()
    shifted[:, 1:] += torch.tensor([16, -32, 48])
    with torch.no_grad():
        ref = net(x).features
        moved = net(with_coords(x, shifted)).features
        off_grid = x.coords.clone()
        off_grid[:, 1] += 1  # not a multiple of the deepest stride: the pooling cells change
        other = net(with_coords(x, off_grid)).features
    torch.testing.assert_close(moved, ref, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(other, ref, rtol=1e-3, atol=1e-3)


def test_output_depends_only_on_the_neighbourhood_and_own_sample() -> None:
    net = settled("minkunet18")
    x = scene(3)
    far = scene(4, batch=1)
    far_coords = far.coords.clone()
    far_coords[:, 1] += 2048  # beyond the receptive field, same sample 0
    grown = SparseTensor(torch.cat([x.features, far.features]), torch.cat([x.coords, far_coords]))
    first_only = x.coords[:, 0] == 0
    alone = SparseTensor(x.features[first_only], x.coords[first_only])
    with torch.no_grad():
        ref = net(x).features
        with_far = net(grown).features[: x.num_voxels]
        without_other_sample = net(alone).features
    torch.testing.assert_close(with_far, ref, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(without_other_sample, ref[first_only], rtol=1e-5, atol=1e-5)


# A trained figure, so its bound must hold on any CPU (issue 16): the step lowers the loss by 5.35 under
# every kernel x thread setting (benchmarks/trained_tests_matrix.py), far above the bound.
STEP_DROP = 1e-3


def one_step_drop(seed: int = 0) -> tuple[float, float]:
    """Cross-entropy of a toy position-only labelling before and after one AdamW step of MinkUNet-18."""
    torch.manual_seed(seed)
    net = build_backbone("minkunet18", in_channels=4, out_channels=3).train()
    x = scene(5)
    labels = (x.coords[:, 3] > 0).long() + (x.coords[:, 1] > 0).long()  # depends on position only
    optimizer = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=0.01)
    before = torch.nn.functional.cross_entropy(net(x).features, labels)
    optimizer.zero_grad()
    before.backward()
    optimizer.step()
    after = torch.nn.functional.cross_entropy(net(x).features, labels)
    return before.item(), after.item()


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """The figure `test_one_training_step_reduces_a_toy_loss` asserts, for `benchmarks/trained_tests_matrix.py`."""
    before, after = one_step_drop(seed)
    return [TrainedCheck("loss drop in one step", before - after, STEP_DROP, above=True)]


def test_one_training_step_reduces_a_toy_loss() -> None:
    before, after = one_step_drop()
    assert math.isfinite(before) and after < before - STEP_DROP


def test_unknown_backbone_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="minkunet34"):
        build_backbone("resnet50", in_channels=4)
