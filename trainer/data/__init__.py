"""Streaming the pipeline's shards into training batches (see `batch.py` for the batch layout).

`build_loader` gives one rank's DataLoader of `TripletBatch`es; `describe_data` summarises an output
folder. The split of samples over ranks and workers is documented in `partition`.

Modules: `batch` (the batch layout), `arrays` (one sample's arrays), `index` (frames.parquet ->
`DataIndex`), `reader` (one shard), `stream` (`ShardStream`, the IterableDataset), `augment`,
`collate`, `loader` (`build_loader`), `partition`, `config` (`DataConfig`), `summary` (`describe_data`).
Import a name from the module that defines it.
"""
