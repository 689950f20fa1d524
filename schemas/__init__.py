"""The shard contract: the only thing `superflow.pipeline` and `superflow.trainer` share.

Declarations live in `shards` (the Zarr training shards) and `index_tables` (frames and manifest
Parquet tables), all listed in `catalog.ALL_SPECS`; `tables` and `groups` write and read them with
validation on both sides; `packing.pack_group` and `frames.FrameRow` build what writers pass to them.
`docs/SHARDS.md` is generated from these declarations by `document`.
"""

from superflow.schemas.atomic import atomic_path, stale_temporaries
from superflow.schemas.catalog import ALL_SPECS, spec_by_id
from superflow.schemas.constants import (
    CAMERA_CHANNELS,
    CLASS_NAMES,
    IGNORE_LABEL,
    NUM_CAMERAS,
    NUM_CLASSES,
    class_id,
)
from superflow.schemas.errors import (
    ArtifactNotFoundError,
    ConfigError,
    CorruptChunkError,
    SchemaError,
    SchemaVersionError,
    SuperFlowError,
)
from superflow.schemas.frames import FrameRow, frames_columns
from superflow.schemas.groups import group_dims, open_group, read_rows, row_source, sample_slice, verify_group, write_group
from superflow.schemas.index_tables import FRAMES, MANIFEST, QUARANTINED_PREFIX, STATUS_OK
from superflow.schemas.packing import pack_group, split_group
from superflow.schemas.scans import SCANS, SCANS_DIR, scans_relpath
from superflow.schemas.shards import SHARD, SHARD_DIR, shard_relpath
from superflow.schemas.spec import (
    ArraySpec,
    ArtifactSpec,
    AttrSpec,
    ColumnSpec,
    DimSpec,
    GroupSpec,
    SubgroupSpec,
    TableSpec,
)
from superflow.schemas.tables import check_table_file, read_table, read_tables, write_table

__all__ = [
    "ALL_SPECS",
    "CAMERA_CHANNELS",
    "CLASS_NAMES",
    "FRAMES",
    "IGNORE_LABEL",
    "MANIFEST",
    "NUM_CAMERAS",
    "NUM_CLASSES",
    "QUARANTINED_PREFIX",
    "SCANS",
    "SCANS_DIR",
    "SHARD",
    "SHARD_DIR",
    "STATUS_OK",
    "ArraySpec",
    "ArtifactNotFoundError",
    "ArtifactSpec",
    "AttrSpec",
    "ColumnSpec",
    "ConfigError",
    "CorruptChunkError",
    "DimSpec",
    "FrameRow",
    "GroupSpec",
    "SchemaError",
    "SchemaVersionError",
    "SubgroupSpec",
    "SuperFlowError",
    "TableSpec",
    "atomic_path",
    "check_table_file",
    "class_id",
    "frames_columns",
    "group_dims",
    "open_group",
    "pack_group",
    "read_rows",
    "row_source",
    "read_table",
    "read_tables",
    "sample_slice",
    "scans_relpath",
    "shard_relpath",
    "spec_by_id",
    "split_group",
    "stale_temporaries",
    "verify_group",
    "write_group",
    "write_table",
]
