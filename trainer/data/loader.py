"""`build_loader`: the DataLoader the training loop iterates, one per rank."""

from __future__ import annotations

import logging
import os

from torch.utils.data import DataLoader

from superflow.trainer.data.collate import collate_triplets
from superflow.trainer.data.config import DataConfig
from superflow.trainer.data.index import DataIndex
from superflow.trainer.data.stream import ShardStream, worker_init_fn

logger = logging.getLogger(__name__)


def build_loader(
    data_dir: str | os.PathLike[str],
    config: DataConfig,
    *,
    seed: int,
    epoch: int = 0,
    rank: int | None = None,
    world_size: int | None = None,
    index: DataIndex | None = None,
) -> DataLoader:
    """A DataLoader of `TripletBatch`es over this rank's share of the ok samples of `data_dir`.

    `len(loader)` is the number of batches per epoch on this rank, the same on every rank. Before each
    epoch call `loader.dataset.set_epoch(epoch)`; workers are not persistent, so they pick it up.
    rank / world_size default to torch.distributed's when a process group is initialised.
    """
    stream = ShardStream(
        data_dir, config, seed=seed, epoch=epoch, rank=rank, world_size=world_size, index=index
    )
    loader = DataLoader(
        stream,
        batch_size=config.batch_size,
        collate_fn=collate_triplets,
        num_workers=config.num_workers,
        persistent_workers=False,  # a fresh worker per epoch copies the dataset, set_epoch included
        worker_init_fn=worker_init_fn if config.num_workers > 0 else None,
        drop_last=config.drop_last,
    )
    logger.info(
        "loader for rank %d/%d: %d samples, %d batches of %d per epoch, %d worker(s)",
        stream.rank, stream.world_size, len(stream), len(loader), config.batch_size, config.num_workers,
    )
    return loader
