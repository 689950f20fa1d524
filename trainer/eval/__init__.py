"""Downstream evaluation primitives: mIoU, temporal voting (paper Sec. 4.4), Lovasz loss, label splits, reports.

Every module here is a set of pure functions on torch tensors or numpy arrays; only `splits` reads and
writes a file (one JSON document) and only `report` draws images. Nothing here imports
`superflow.pipeline`: the trainer and the pipeline share only the shard schemas.

Modules: `metrics` (`SegmentationMeter`, mIoU), `voting` (`temporal_voting`), `lovasz`
(`lovasz_softmax`), `splits` (label-fraction split files), `neighbours`, `report` (tables and figures).
Import a name from the module that defines it.
"""
