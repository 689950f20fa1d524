"""The epoch split over ranks and workers (`trainer.data.partition`), on plain shard sizes."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.data.partition import (
    buffered_shuffle,
    plan_worker,
    samples_per_rank,
    worker_sample_counts,
)


def _plans(sizes: tuple[int, ...], *, world: int, workers: int, batch: int, drop_last: bool,
           seed: int = 0, epoch: int = 0) -> dict[tuple[int, int], list[tuple[int, int]]]:
    return {
        (r, w): [tuple(row) for row in plan_worker(
            sizes, seed=seed, epoch=epoch, rank=r, world_size=world, worker=w, num_workers=workers,
            batch_size=batch, drop_last=drop_last,
        ).tolist()]
        for r in range(world) for w in range(workers)
    }


@pytest.mark.parametrize("sizes", [(5, 3, 4, 4), (16,), (2, 2, 2, 2, 2, 2, 2, 2), (7, 1, 8)])
def test_every_sample_exactly_once_when_divisible(sizes: tuple[int, ...]) -> None:
    plans = _plans(sizes, world=2, workers=2, batch=2, drop_last=True)
    seen = [row for rows in plans.values() for row in rows]
    everything = [(s, p) for s, n in enumerate(sizes) for p in range(n)]
    assert sorted(seen) == everything  # 16 samples, R * B = 4 divides: nothing dropped


def test_remainder_dropped_deterministically_and_ranks_equal() -> None:
    sizes = (5, 3, 4, 5)  # 17 samples, R * B = 4: one dropped
    plans = _plans(sizes, world=2, workers=2, batch=2, drop_last=True)
    seen = [row for rows in plans.values() for row in rows]
    assert len(seen) == len(set(seen)) == 16
    per_rank = [sum(len(plans[(r, w)]) for w in range(2)) for r in range(2)]
    assert per_rank == [8, 8]
    assert all(len(rows) % 2 == 0 for rows in plans.values())  # full batches only
    assert plans == _plans(sizes, world=2, workers=2, batch=2, drop_last=True)
    other = _plans(sizes, world=2, workers=2, batch=2, drop_last=True, epoch=1)
    assert other != plans
    everything = {(s, p) for s, n in enumerate(sizes) for p in range(n)}
    dropped = {e: everything - {row for rows in _plans(sizes, world=2, workers=2, batch=2, drop_last=True,
                                                            epoch=e).values() for row in rows}
               for e in range(6)}
    assert all(len(d) == 1 for d in dropped.values())
    assert len(set.union(*dropped.values())) > 1  # another epoch drops another sample


def test_without_drop_last_at_most_one_partial_batch_per_rank() -> None:
    sizes = (6, 5)  # 11 samples over 2 ranks: 5 each, one dropped; batch 2 -> 2 full + 1 partial
    plans = _plans(sizes, world=2, workers=2, batch=2, drop_last=False)
    for r in range(2):
        counts = [len(plans[(r, w)]) for w in range(2)]
        assert sum(counts) == 5
        assert sum(-(-c // 2) for c in counts) == 3 == -(-5 // 2)  # batches the DataLoader yields == len


def test_fewer_shards_than_units_split_by_samples() -> None:
    plans = _plans((9,), world=2, workers=2, batch=2, drop_last=True)  # one shard, four units
    assert [len(plans[k]) for k in sorted(plans)] == [2, 2, 2, 2]
    assert {s for rows in plans.values() for s, _ in rows} == {0}


def test_worker_runs_are_contiguous_in_shard_order() -> None:
    sizes = (4, 4, 4, 4, 4, 4, 4, 4)
    plans = _plans(sizes, world=2, workers=2, batch=2, drop_last=True)
    for rows in plans.values():  # whole shards per worker when shards outnumber the units
        shards = [s for s, _ in rows]
        assert len(set(shards)) == 2 and all(shards.count(s) == 4 for s in set(shards))


def test_counts_helpers() -> None:
    assert samples_per_rank(17, 2, 2, True) == 8
    assert samples_per_rank(17, 2, 2, False) == 8
    assert samples_per_rank(3, 2, 2, True) == 0
    assert worker_sample_counts(10, 3, 2) == [4, 4, 2]
    assert worker_sample_counts(11, 3, 2) == [4, 4, 3]
    assert worker_sample_counts(5, 2, 2) == [3, 2]
    assert worker_sample_counts(3, 4, 4) == [3, 0, 0, 0]


def test_seed_changes_order_and_same_seed_repeats() -> None:
    a = _plans((3, 3, 3, 3), world=1, workers=1, batch=1, drop_last=True, seed=1)
    b = _plans((3, 3, 3, 3), world=1, workers=1, batch=1, drop_last=True, seed=1)
    c = _plans((3, 3, 3, 3), world=1, workers=1, batch=1, drop_last=True, seed=2)
    assert a == b and a != c


def test_buffered_shuffle_is_a_local_permutation() -> None:
    items = list(range(50))
    out = list(buffered_shuffle(items, 8, np.random.default_rng(0)))
    assert sorted(out) == items and out != items
    assert all(i - out.index(i) <= 8 for i in items)  # an item moves at most the buffer size earlier
    assert list(buffered_shuffle(items, 1, np.random.default_rng(0))) == items
    assert list(buffered_shuffle(items[:3], 8, np.random.default_rng(0))) != []
