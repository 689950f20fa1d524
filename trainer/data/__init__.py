"""Streaming the pipeline's shards into training batches (see `batch.py` for the batch layout).

`build_loader` gives one rank's DataLoader of `TripletBatch`es; `describe_data` summarises an output
folder. The split of samples over ranks and workers is documented in `partition`.
"""

from superflow.trainer.data.arrays import CloudArrays, FrameArrays, SampleItem
from superflow.trainer.data.batch import CloudBatch, FrameBatch, TripletBatch
from superflow.trainer.data.collate import collate_triplets
from superflow.trainer.data.config import AugmentConfig, DataConfig
from superflow.trainer.data.index import DataIndex, SampleRef, load_index
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.stream import ShardStream, worker_init_fn
from superflow.trainer.data.summary import DataSummary, describe_data

__all__ = [
    "AugmentConfig",
    "CloudArrays",
    "CloudBatch",
    "DataConfig",
    "DataIndex",
    "DataSummary",
    "FrameArrays",
    "FrameBatch",
    "SampleItem",
    "SampleRef",
    "ShardStream",
    "TripletBatch",
    "build_loader",
    "collate_triplets",
    "describe_data",
    "load_index",
    "worker_init_fn",
]
