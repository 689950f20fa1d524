"""`build_loader`: the DataLoader the training loop iterates, one per rank."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from typing import Any

from torch.utils.data import DataLoader

from superflow.schemas.errors import SuperFlowError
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
    loader = ShardLoader(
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


class ShardLoader(DataLoader):
    """A DataLoader whose worker processes report SuperFlow errors as the error itself.

    torch re-raises a worker's exception with the worker's whole traceback as its message; a corrupt
    chunk met in a worker would reach the user as a page of traceback. Here the error keeps its type
    and gets back its own one-line message (naming the shard and the array).
    """

    def __iter__(self) -> Iterator[Any]:
        batches = super().__iter__()
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except SuperFlowError as error:
                raise _unwrapped(error) from None
            yield batch


def _unwrapped(error: SuperFlowError) -> SuperFlowError:
    """`error` with torch's "Caught X in DataLoader worker process N. Original Traceback ..." removed."""
    text = str(error)
    kind = type(error)
    for marker in (f"{kind.__module__}.{kind.__qualname__}: ", f"{kind.__qualname__}: "):
        if text.startswith("Caught ") and marker in text:
            message = text.rsplit(marker, 1)[1].strip()
            try:
                return kind(message)
            except TypeError:  # an error type that takes other arguments keeps torch's message
                return error
    return error
