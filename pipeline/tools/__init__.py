"""Tools over a finished output folder: `validate` (every check), `inspect` (a summary, one sample, a
PNG through `visualize`) and `provenance` (does config.yaml describe the shards?)."""
