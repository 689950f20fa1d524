"""Kernel maps against a brute-force search, and the CSR sums against index_add_."""

from __future__ import annotations

import pytest
import torch

from superflow.trainer.errors import TrainerError
from superflow.trainer.sparse import hashing
from superflow.trainer.sparse.kernel_map import downsample, submanifold_map
from superflow.trainer.sparse.scatter import scatter_matrix
from superflow.trainer.sparse.tensor import KernelMapCache


def brute_force_pairs(coords: torch.Tensor, kernel_size: int) -> set[tuple[int, int, int]]:
    """Every (offset, input row, output row) of a submanifold conv, by a dict over the sites."""
    where = {tuple(c): i for i, c in enumerate(coords.tolist())}
    offsets = hashing.kernel_offsets(kernel_size).tolist()
    centre = len(offsets) // 2
    pairs = set()
    for o, (b, x, y, z) in enumerate(coords.tolist()):
        for k, (dx, dy, dz) in enumerate(offsets):
            i = where.get((b, x + dx, y + dy, z + dz))
            if i is not None and k != centre:
                pairs.add((k, i, o))
    return pairs


def map_pairs(coords: torch.Tensor, kernel_size: int) -> set[tuple[int, int, int]]:
    kmap = submanifold_map(coords, kernel_size, KernelMapCache())
    return {(k, int(i), int(o)) for k, ins, outs in kmap.pairs for i, o in zip(ins, outs)}


@pytest.mark.parametrize("kernel_size", [3, 5])
@pytest.mark.parametrize("shuffle", [False, True])
def test_submanifold_map_finds_exactly_the_neighbours(kernel_size: int, shuffle: bool) -> None:
    gen = torch.Generator().manual_seed(kernel_size)
    # Columns crowded in z (the column search's window) and sites at negative coordinates.
    coords = (torch.rand((2, 7, 5, 9), generator=gen) < 0.45).nonzero()
    coords[:, 1:] -= torch.tensor([3, 2, 4])
    if shuffle:
        coords = coords[torch.randperm(coords.shape[0], generator=gen)]
    assert map_pairs(coords, kernel_size) == brute_force_pairs(coords, kernel_size)


def test_pairs_of_one_offset_come_in_increasing_output_rows() -> None:
    coords = (torch.rand((1, 6, 6, 6), generator=torch.Generator().manual_seed(1)) < 0.5).nonzero()
    kmap = submanifold_map(coords, 3, KernelMapCache())
    assert list(kmap.kernel_ids) == sorted(kmap.kernel_ids) and 13 not in kmap.kernel_ids
    for _, _, outs in kmap.pairs:
        assert bool((outs[1:] > outs[:-1]).all())


def test_neighbour_table_marks_missing_sites() -> None:
    coords = torch.tensor([[0, 0, 0, 0], [0, 0, 0, 1], [0, 5, 5, 5]])
    table = hashing.neighbour_table(hashing.encode(coords), 3)
    up = ((1 * 3 + 1) * 3) + 2  # offset (0, 0, +1)
    assert table[up].tolist() == [1, -1, -1]
    assert table[13].tolist() == [0, 1, 2]  # the centre is the row itself
    assert int((table >= 0).sum()) == 5  # three centres and the two z-neighbours


def test_duplicate_rows_are_refused_sorted_or_not() -> None:
    for coords in (torch.tensor([[0, 1, 1, 1], [0, 1, 1, 1]]), torch.tensor([[0, 2, 0, 0], [0, 1, 1, 1], [0, 2, 0, 0]])):
        with pytest.raises(TrainerError, match="duplicate rows"):
            submanifold_map(coords, 3, KernelMapCache())


def test_scatter_matrix_sums_like_index_add() -> None:
    gen = torch.Generator().manual_seed(2)
    rows = torch.randint(0, 7, (40,), generator=gen)
    values = torch.randn((40, 3), generator=gen, dtype=torch.float64)
    expected = torch.zeros((9, 3), dtype=torch.float64).index_add_(0, rows, values)
    torch.testing.assert_close(scatter_matrix(rows, 9, torch.float64) @ values, expected)


def test_a_swapped_map_reuses_the_matrices_of_its_original() -> None:
    coords = (torch.rand((1, 6, 6, 6), generator=torch.Generator().manual_seed(3)) < 0.5).nonzero()
    down = downsample(coords, KernelMapCache()).kernel_map
    built = down.scatter("in", coords.shape[0], torch.float32)
    up = down.swapped(coords.shape[0])
    assert up.scatter("out", coords.shape[0], torch.float32) is built
    with pytest.raises(TrainerError, match="'out' or 'in'"):
        up.scatter("sideways", 3, torch.float32)


def test_a_smaller_kernel_map_taken_from_a_larger_one_equals_its_own_search() -> None:
    coords = (torch.rand((2, 7, 6, 8), generator=torch.Generator().manual_seed(4)) < 0.4).nonzero()
    searched = submanifold_map(coords, 3, KernelMapCache())
    cache = KernelMapCache()
    submanifold_map(coords, 5, cache)
    derived = submanifold_map(coords, 3, cache)
    assert derived.kernel_ids == searched.kernel_ids and derived.counts == searched.counts
    assert torch.equal(derived.in_idx, searched.in_idx) and torch.equal(derived.out_idx, searched.out_idx)
    assert derived.identity == searched.identity == 13


def test_a_one_voxel_kernel_is_the_identity_alone_and_still_refuses_duplicates() -> None:
    coords = torch.tensor([[0, 0, 0, 0], [0, 0, 0, 1]])
    kmap = submanifold_map(coords, 1, KernelMapCache())
    assert kmap.kernel_ids == () and kmap.identity == 0 and kmap.num_out == 2
    with pytest.raises(TrainerError, match="duplicate rows"):
        submanifold_map(torch.tensor([[0, 0, 0, 0], [0, 0, 0, 0]]), 1, KernelMapCache())
