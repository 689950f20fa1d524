"""The one explicit list of every artifact spec: the docs generator walks it, tests round-trip it.

To add an artifact (for example an intermediate stage output): declare its `TableSpec`/`GroupSpec` in a
small module of its own following `shards.py`/`index_tables.py`, give it a new `id`, version 1, the
stage that produces it and its layout `path`, then append it to `ALL_SPECS` and regenerate the docs with
`python -m superflow.schemas.document > docs/SHARDS.md`.
"""

from __future__ import annotations

from superflow.schemas.errors import SchemaError
from superflow.schemas.index_tables import FRAMES, MANIFEST
from superflow.schemas.scans import SCANS
from superflow.schemas.shards import SHARD
from superflow.schemas.spec import ArtifactSpec

ALL_SPECS: tuple[ArtifactSpec, ...] = (FRAMES, SHARD, MANIFEST, SCANS)


def check_catalog(specs: tuple[ArtifactSpec, ...]) -> None:
    """Two specs may share neither an id nor a layout path (a reader could not tell them apart)."""
    for attr in ("id", "path"):
        values = [getattr(s, attr) for s in specs]
        dupes = sorted({v for v in values if values.count(v) > 1})
        if dupes:
            raise SchemaError(f"ALL_SPECS: duplicate {attr}(s) {dupes}")


def spec_by_id(schema_id: str) -> ArtifactSpec:
    """The spec with this id; SchemaError listing the known ids otherwise."""
    for spec in ALL_SPECS:
        if spec.id == schema_id:
            return spec
    raise SchemaError(f"unknown schema id {schema_id!r}; known: {[s.id for s in ALL_SPECS]}")


check_catalog(ALL_SPECS)
