"""`ShardStream`: an IterableDataset that streams one rank's share of the ok samples, one epoch at a time.

The split over ranks and workers is `partition.plan_worker` (its module docstring states the rule).
Randomness is explicit: shard order and dropped samples from (seed, epoch); the shuffle buffer from
(seed, epoch, rank, worker); each frame's augmentation from (seed, epoch, sample, frame slot), so an
augmentation does not depend on how many ranks or workers there are.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import IterableDataset, get_worker_info

from superflow.schemas.errors import ConfigError
from superflow.trainer.data.arrays import FrameArrays, SampleItem
from superflow.trainer.data.augment import augment_frame, sample_aug_from_lidar
from superflow.trainer.data.config import DataConfig
from superflow.trainer.data.index import DataIndex, SampleRef, load_index
from superflow.trainer.data.partition import (
    AUGMENT_TAG,
    BUFFER_TAG,
    buffered_shuffle,
    plan_worker,
    samples_per_rank,
)
from superflow.trainer.data.reader import ShardReader
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

# Frame slots for the augmentation seed: t - dt, t, t + dt get independent transforms.
_PREV, _CURRENT, _NEXT = 0, 1, 2


def resolve_rank(rank: int | None, world_size: int | None) -> tuple[int, int]:
    """(rank, world_size): as given, else from an initialised torch.distributed group, else (0, 1)."""
    if rank is None and world_size is None:
        if dist.is_available() and dist.is_initialized():
            return dist.get_rank(), dist.get_world_size()
        return 0, 1
    if rank is None or world_size is None:
        raise ConfigError(
            f"give both rank and world_size or neither (got rank={rank}, world_size={world_size})"
        )
    if world_size < 1 or not 0 <= rank < world_size:
        raise ConfigError(f"need 0 <= rank < world_size, got rank={rank}, world_size={world_size}")
    return rank, world_size


class ShardStream(IterableDataset[SampleItem]):
    """One rank's samples of one epoch, as `SampleItem`s (numpy arrays, ids sample-local).

    `len(stream)` is the rank's samples per epoch, equal on every rank; batch with
    `config.batch_size` (as `build_loader` does) so that `len(DataLoader)` is its batch count.

    Args:
        data_dir: the pipeline's output folder (frames.parquet, shards/).
        config: the loader configuration.
        seed: the run's seed (>= 0).
        epoch: the first epoch to stream; change it with `set_epoch`.
        rank / world_size: this process's DDP rank; both None reads them from torch.distributed.
        index: an already loaded index of `data_dir` (saves reading frames.parquet again).
    """

    def __init__(
        self,
        data_dir: str | os.PathLike[str],
        config: DataConfig,
        *,
        seed: int,
        epoch: int = 0,
        rank: int | None = None,
        world_size: int | None = None,
        index: DataIndex | None = None,
    ) -> None:
        super().__init__()
        if seed < 0 or epoch < 0:
            raise ConfigError(f"seed and epoch must be >= 0, got seed={seed}, epoch={epoch}")
        self.config = config
        self.seed = seed
        self.epoch = epoch
        self.rank, self.world_size = resolve_rank(rank, world_size)
        self.index = index if index is not None else load_index(data_dir)
        self.samples_per_rank = samples_per_rank(
            self.index.num_samples, self.world_size, config.batch_size, config.drop_last
        )
        if self.samples_per_rank == 0:
            raise TrainerError(
                f"{self.index.root}: {self.index.num_samples} ok samples cannot give every one of "
                f"{self.world_size} rank(s) a batch of {config.batch_size}; lower data.batch_size, "
                "set data.drop_last=false, or preprocess more scenes with `superflow-pipeline run`"
            )

    def set_epoch(self, epoch: int) -> None:
        """Stream `epoch` next (call before iterating the DataLoader: workers copy the dataset then)."""
        if epoch < 0:
            raise ConfigError(f"epoch must be >= 0, got {epoch}")
        self.epoch = epoch

    def __len__(self) -> int:
        return self.samples_per_rank

    def worker_plan(self, worker: int, num_workers: int) -> list[SampleRef]:
        """The samples worker `worker` of `num_workers` reads this epoch, before the shuffle buffer."""
        return [ref for _, ref in self._plan_with_shards(worker, num_workers)]

    def __iter__(self) -> Iterator[SampleItem]:
        info = get_worker_info()
        worker, num_workers = (0, 1) if info is None else (info.id, info.num_workers)
        plan = self._plan_with_shards(worker, num_workers)
        rng = np.random.default_rng([self.seed, self.epoch, self.rank, worker, BUFFER_TAG])
        readers: dict[int, ShardReader] = {}  # opened lazily, in this process, on first use
        for shard, ref in buffered_shuffle(plan, self.config.shuffle_buffer, rng):
            if shard not in readers:
                readers[shard] = self._reader(shard)
            yield self._load(readers[shard], ref)

    def _plan_with_shards(self, worker: int, num_workers: int) -> list[tuple[int, SampleRef]]:
        rows = plan_worker(
            self.index.shard_sizes,
            seed=self.seed,
            epoch=self.epoch,
            rank=self.rank,
            world_size=self.world_size,
            worker=worker,
            num_workers=num_workers,
            batch_size=self.config.batch_size,
            drop_last=self.config.drop_last,
        )
        return [(int(s), self.index.samples[int(s)][int(p)]) for s, p in rows]

    def _reader(self, shard: int) -> ShardReader:
        return ShardReader(
            self.index.shard_path(shard),
            {ref.index_in_shard: ref.token for ref in self.index.samples[shard]},
            load_dense=self.config.dense,
            max_dense_sweeps=self.config.max_dense_sweeps,
            intensity_scale=self.config.intensity_scale,
        )

    def _load(self, reader: ShardReader, ref: SampleRef) -> SampleItem:
        if not self.config.temporal:
            raw = reader.read(ref.index_in_shard)
            return SampleItem(self._augment(raw, ref, _CURRENT), None, None, False, False)
        # A missing neighbour reads as the sample itself: it stands in (augmented independently).
        prev_index = ref.prev_index if ref.prev_index >= 0 else ref.index_in_shard
        next_index = ref.next_index if ref.next_index >= 0 else ref.index_in_shard
        prev_raw, raw, next_raw = reader.read_many([prev_index, ref.index_in_shard, next_index])
        return SampleItem(
            current=self._augment(raw, ref, _CURRENT),
            prev=self._augment(prev_raw, ref, _PREV),
            next=self._augment(next_raw, ref, _NEXT),
            prev_is_fallback=ref.prev_index < 0,
            next_is_fallback=ref.next_index < 0,
        )

    def _augment(self, frame: FrameArrays, ref: SampleRef, slot: int) -> FrameArrays:
        if not self.config.augment.enabled:
            return frame
        rng = np.random.default_rng([self.seed, self.epoch, ref.global_index, slot, AUGMENT_TAG])
        return augment_frame(frame, sample_aug_from_lidar(self.config.augment, rng))


def worker_init_fn(worker_id: int) -> None:
    """DataLoader worker setup: one torch thread per worker, so W workers do not oversubscribe the CPU."""
    del worker_id  # every worker is set up the same way; its id only matters to `ShardStream`
    torch.set_num_threads(1)
