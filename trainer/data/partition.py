"""How one epoch's samples are split over DDP ranks and DataLoader workers: pure functions of the seed.

The rule (one epoch, T ok samples in shards of sizes s_0..s_{k-1}, R ranks, W workers, batch B):

1. Shard order: a permutation of the shards drawn from (seed, epoch). Laying the shards end to end in
   that order, each in its stored sample order, gives the epoch's sample sequence of length T.
2. Equal ranks: every rank gets the same number of samples, n = floor(T / (R B)) B with drop_last
   (full batches only) or n = floor(T / R) without. The T - R n left-over samples (fewer than R B,
   or fewer than R) are dropped at positions drawn from (seed, epoch), so another epoch drops others.
3. Ranks: rank r takes the contiguous run [r n, (r + 1) n) of the remaining sequence.
4. Workers: the rank's n samples form floor(n / B) full batches (plus a remainder of n mod B samples
   when not drop_last). Worker w gets a contiguous run of whole batches, the first (full mod W)
   workers one batch more; the remainder joins a worker holding the fewest batches. So every worker
   but at most one yields full batches and the rank yields exactly ceil(n / B) (or n / B) batches,
   which is what `len(DataLoader)` computes from `len(dataset) = n`.

Because runs are contiguous in the shard-ordered sequence, a worker reads whole shards when shards
outnumber R W, and only the shards at its run's two ends are shared with a neighbour; with fewer shards
than R W the same rule simply splits shards by samples. Over all ranks and workers every kept sample
appears exactly once, and all of them do when R B (or R) divides T.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TypeVar

import numpy as np

T = TypeVar("T")

# Distinct stream tags, so the generators drawn from one (seed, epoch) are independent.
ORDER_TAG = 0x5AD0
DROP_TAG = 0xD809
BUFFER_TAG = 0xB0FF
AUGMENT_TAG = 0xA06


def samples_per_rank(total: int, world_size: int, batch_size: int, drop_last: bool) -> int:
    """n, the samples every rank gets per epoch (rule 2)."""
    if drop_last:
        return (total // (world_size * batch_size)) * batch_size
    return total // world_size


def worker_sample_counts(per_rank: int, num_workers: int, batch_size: int) -> list[int]:
    """Samples of each of `num_workers` workers of one rank (rule 4); they sum to `per_rank`."""
    full, remainder = divmod(per_rank, batch_size)
    base, extra = divmod(full, num_workers)
    counts = [batch_size * (base + (w < extra)) for w in range(num_workers)]
    counts[extra % num_workers] += remainder  # worker `extra` (or 0 when extra == 0) holds `base` batches
    return counts


def shard_order(num_shards: int, *, seed: int, epoch: int) -> np.ndarray:
    """(num_shards,) int64 permutation: the epoch's shard order (rule 1)."""
    return np.random.default_rng([seed, epoch, ORDER_TAG]).permutation(num_shards)


def plan_worker(
    shard_sizes: Sequence[int],
    *,
    seed: int,
    epoch: int,
    rank: int,
    world_size: int,
    worker: int,
    num_workers: int,
    batch_size: int,
    drop_last: bool,
) -> np.ndarray:
    """(k, 2) int64 rows (shard, position within the shard's ok samples) one worker reads, in order."""
    sizes = np.asarray(shard_sizes, dtype=np.int64)
    total = int(sizes.sum())
    order = shard_order(len(sizes), seed=seed, epoch=epoch)
    ordered = sizes[order]
    shard = np.repeat(order, ordered)
    position = np.arange(total) - np.repeat(np.cumsum(ordered) - ordered, ordered)
    per_rank = samples_per_rank(total, world_size, batch_size, drop_last)
    dropped = total - per_rank * world_size
    if dropped:
        drop = np.random.default_rng([seed, epoch, DROP_TAG]).choice(total, size=dropped, replace=False)
        keep = np.ones(total, dtype=bool)
        keep[drop] = False
        shard, position = shard[keep], position[keep]
    counts = worker_sample_counts(per_rank, num_workers, batch_size)
    start = rank * per_rank + sum(counts[:worker])
    stop = start + counts[worker]
    return np.stack([shard[start:stop], position[start:stop]], axis=1)


def buffered_shuffle(items: Sequence[T], buffer_size: int, rng: np.random.Generator) -> Iterator[T]:
    """Yield `items` mixed by a shuffle buffer of `buffer_size` (<= 1: in order).

    Each incoming item replaces a uniformly chosen buffered one, which is yielded; what is left at the
    end comes out in random order. An item moves at most about `buffer_size` places earlier, so reads
    stay close to the shards' storage order.
    """
    if buffer_size <= 1:
        yield from items
        return
    buffer: list[T] = []
    for item in items:
        if len(buffer) < buffer_size:
            buffer.append(item)
            continue
        j = int(rng.integers(buffer_size))
        yield buffer[j]
        buffer[j] = item
    for j in rng.permutation(len(buffer)):
        yield buffer[int(j)]
