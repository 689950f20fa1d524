"""Streaming the pipeline's shards into training batches (see `batch.py` for the batch layout)."""
