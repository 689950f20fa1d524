"""Voxelisation and the SparseTensor / offsets helpers, on hand-made examples."""

from __future__ import annotations

import pytest
import torch

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse.tensor import SparseTensor, batch_index_from_offsets, offsets_from_batch_index
from superflow.trainer.sparse.voxelize import VoxelSpec, voxelize

torch.set_num_threads(1)


def test_cubic_voxels_hand_example() -> None:
    points = torch.tensor(
        [[0.5, 0.5, 0.5], [0.6, 0.2, 0.9], [-0.5, 0.0, 0.0], [0.1, 0.1, 0.1]]  # sample 1 = last row
    )
    feats = torch.tensor([[1.0], [3.0], [5.0], [7.0]])
    vox = voxelize(points, feats, torch.tensor([0, 3, 4]), VoxelSpec.cubic(1.0))
    assert vox.coords.tolist() == [[0, -1, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0]]
    assert vox.features.flatten().tolist() == [5.0, 2.0, 7.0]
    assert vox.inverse.tolist() == [1, 1, 0, 2]
    assert vox.counts.tolist() == [1, 2, 1]
    assert vox.offsets.tolist() == [0, 2, 3]
    # voxel predictions come back to the points through the inverse index
    assert vox.features[vox.inverse].flatten().tolist() == [2.0, 2.0, 5.0, 7.0]


def test_default_voxel_is_ten_centimetres() -> None:
    points = torch.tensor([[0.05, 0.0, 0.0], [0.15, 0.0, 0.0], [-0.05, -0.05, 0.25]])
    vox = voxelize(points, torch.zeros((3, 1)), torch.tensor([0, 3]))
    assert vox.coords[:, 1:].tolist() == [[-1, -1, 2], [0, 0, 0], [1, 0, 0]]


def test_cylindrical_voxels_rho_phi_z_and_the_azimuth_wrap() -> None:
    points = torch.tensor(
        [[1.05, 0.0, 0.0], [0.0, 1.05, 0.35], [-1.05, 0.0, 0.0], [-1.05, -1e-9, -0.05]], dtype=torch.float64
    )
    vox = voxelize(points, torch.zeros((4, 1), dtype=torch.float64), torch.tensor([0, 4]), VoxelSpec.cylindrical())
    cells = vox.coords[vox.inverse, 1:].tolist()
    # rho 1.05 m -> 10; phi 0, 90, +180 (wrapped to -180) and -180 degrees; z 0, 0.35 -> 3, -0.05 -> -1
    assert cells == [[10, 0, 0], [10, 90, 3], [10, -180, 0], [10, -180, -1]]


def test_empty_sample_keeps_its_offsets_slot() -> None:
    points = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    vox = voxelize(points, torch.ones((2, 2)), torch.tensor([0, 1, 1, 2]))
    assert vox.offsets.tolist() == [0, 1, 1, 2]
    assert vox.coords[:, 0].tolist() == [0, 2]


def test_voxelize_rejects_bad_inputs() -> None:
    with pytest.raises(TrainerError, match="offsets end"):
        voxelize(torch.zeros((2, 3)), torch.zeros((2, 1)), torch.tensor([0, 1]))
    with pytest.raises(TrainerError, match="NaN"):
        voxelize(torch.tensor([[float("nan"), 0.0, 0.0]]), torch.zeros((1, 1)), torch.tensor([0, 1]))
    with pytest.raises(TrainerError, match="coarser voxel size"):
        voxelize(torch.tensor([[5000.0, 0.0, 0.0]]), torch.zeros((1, 1)), torch.tensor([0, 1]))
    with pytest.raises(TrainerError, match="unknown voxel grid kind"):
        VoxelSpec("spherical", (1.0, 1.0, 1.0))  # type: ignore[arg-type]


def test_offsets_round_trip() -> None:
    offsets = torch.tensor([0, 2, 2, 5])
    batch = batch_index_from_offsets(offsets)
    assert batch.tolist() == [0, 0, 2, 2, 2]
    assert offsets_from_batch_index(batch, batch_size=3).tolist() == offsets.tolist()
    with pytest.raises(TrainerError, match="sorted"):
        offsets_from_batch_index(torch.tensor([1, 0]))


def test_sparse_tensor_validates_and_widens_int32() -> None:
    x = SparseTensor(torch.zeros((2, 3)), torch.zeros((2, 4), dtype=torch.int32))
    assert x.coords.dtype == torch.int64 and x.num_voxels == 2 and x.num_channels == 3
    with pytest.raises(TrainerError, match="match"):
        SparseTensor(torch.zeros((3, 3)), torch.zeros((2, 4), dtype=torch.int64))
    with pytest.raises(TrainerError, match="float"):
        SparseTensor(torch.zeros((2, 3), dtype=torch.int64), torch.zeros((2, 4), dtype=torch.int64))
    with pytest.raises(TrainerError, match=r"\(N, 4\)"):
        SparseTensor(torch.zeros((2, 3)), torch.zeros((2, 3), dtype=torch.int64))
