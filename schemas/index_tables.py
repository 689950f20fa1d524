"""The Parquet tables beside the shards: the frame index (`frames.parquet`) and the run manifest.

`frames.parquet` is what a trainer opens first: one row per keyframe, saying in which shard and at which
position its arrays live, with its temporal neighbours and counts, so sampling and filtering need no
shard to be opened.
"""

from __future__ import annotations

import pyarrow as pa

from superflow.schemas.spec import ColumnSpec, TableSpec

STATUS_OK = "ok"
QUARANTINED_PREFIX = "quarantined:"

FRAMES = TableSpec(
    id="superflow.frames",
    version=1,
    produced_by="write",
    path="frames.parquet",
    description=(
        "The frame index: one row per keyframe, quarantined ones included, ordered by shard then "
        "index_in_shard."
    ),
    columns=(
        ColumnSpec("sample_token", pa.string(), "dataset's keyframe (sample) token, unique"),
        ColumnSpec("scene_token", pa.string(), "token of the scene the keyframe belongs to"),
        ColumnSpec("scene_name", pa.string(), "human-readable scene name, e.g. scene-0061"),
        ColumnSpec("dataset", pa.string(), "dataset name and version, e.g. nuscenes/v1.0-mini"),
        ColumnSpec("timestamp_us", pa.int64(), "keyframe LiDAR timestamp", unit="us since Unix epoch"),
        ColumnSpec(
            "shard", pa.string(),
            'shard group path relative to the output root, e.g. shards/shard-00000.zarr; "" if quarantined',
        ),
        ColumnSpec(
            "index_in_shard", pa.int32(),
            "sample's position in the shard (its offsets index, attr sample_tokens order); -1 if quarantined",
        ),
        ColumnSpec(
            "prev_sample_token", pa.string(),
            "temporal neighbour at t-dt in the same shard; null when there is none", nullable=True,
        ),
        ColumnSpec(
            "next_sample_token", pa.string(),
            "temporal neighbour at t+dt in the same shard; null when there is none", nullable=True,
        ),
        ColumnSpec("num_points", pa.int32(), "keyframe points (rows of the sample in `points`)"),
        ColumnSpec("num_dense_points", pa.int32(), "dense points (rows of the sample in `dense`)"),
        ColumnSpec("num_superpixels", pa.int32(), "superpixels (rows of the sample in `superpixels`)"),
        ColumnSpec(
            "global_from_lidar", pa.list_(pa.float64(), 16),
            "4x4 keyframe LiDAR -> global transform, row-major (reshape(4, 4))",
            unit="m", frame="global <- LiDAR",
        ),
        ColumnSpec("superpixel_backend", pa.string(), "superpixel backend name, e.g. slic"),
        ColumnSpec("teacher", pa.string(), "frozen image teacher, e.g. dinov2_vitb14 or demo-random-init"),
        ColumnSpec(
            "status", pa.string(), '"ok", or "quarantined:<reason>" for a keyframe left out of the shards',
            choices=(STATUS_OK, QUARANTINED_PREFIX + "*"),
        ),
    ),
)

MANIFEST = TableSpec(
    id="superflow.manifest",
    version=1,
    produced_by="write",
    path="manifest.parquet",
    description=(
        "What every stage did to every sample, merged from the per-worker manifests at the end of a run; "
        "the fingerprint decides whether a later run may skip the (sample, stage)."
    ),
    columns=(
        ColumnSpec("sample_token", pa.string(), "keyframe (sample) token"),
        ColumnSpec("stage", pa.string(), "stage name, e.g. write"),
        ColumnSpec(
            "fingerprint", pa.string(),
            "hex digest of stage name, stage version, its config slice and its inputs' fingerprints",
        ),
        ColumnSpec("status", pa.string(), "outcome for this sample", choices=(STATUS_OK, "quarantined")),
        ColumnSpec("reason", pa.string(), "why the sample was quarantined; null when ok", nullable=True),
        ColumnSpec(
            "shard", pa.string(), "shard path relative to the output root, for stages that write shards",
            nullable=True,
        ),
    ),
)
