"""The cache-driven trainer: streams shards, pretrains a sparse 3D backbone, evaluates it."""
