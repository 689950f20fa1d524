"""The run manifest: every unit's sidecars merged into one Parquet table, one row per (sample, stage).

Only sidecars whose fingerprint matches the current config are merged, so the manifest never mixes in
outputs made with another config. The schema is declared here (not inferred from the rows), and its id
and version are stored in the Parquet metadata and checked on read.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from superflow.pipeline.dag.store import ArtifactStore, Sidecar
from superflow.pipeline.dag.units import WorkUnit
from superflow.schemas.atomic import atomic_write
from superflow.schemas.errors import SchemaVersionError

MANIFEST_FILE = "manifest.parquet"
MANIFEST_SCHEMA_ID = "superflow.run-manifest"
MANIFEST_SCHEMA_VERSION = 1
MANIFEST_SCHEMA = pa.schema(
    [
        pa.field("sample_token", pa.string(), nullable=False),
        pa.field("unit", pa.string(), nullable=False),
        pa.field("stage", pa.string(), nullable=False),
        pa.field("fingerprint", pa.string(), nullable=False),
        pa.field("status", pa.string(), nullable=False),  # ok | quarantined | skipped
        pa.field("reason", pa.string(), nullable=True),  # null exactly when status is ok
    ],
    metadata={"schema_id": MANIFEST_SCHEMA_ID, "schema_version": str(MANIFEST_SCHEMA_VERSION)},
)


def manifest_table(sidecars: Sequence[Sidecar]) -> pa.Table:
    """One row per (sample, stage) of the given sidecars, in the order given."""
    columns: dict[str, list[str | None]] = {name: [] for name in MANIFEST_SCHEMA.names}
    for sidecar in sidecars:
        for token, state in sidecar.samples.items():
            columns["sample_token"].append(token)
            columns["unit"].append(sidecar.unit)
            columns["stage"].append(sidecar.stage)
            columns["fingerprint"].append(sidecar.fingerprint)
            columns["status"].append(state.status)
            columns["reason"].append(state.reason)
    return pa.Table.from_pydict(columns, schema=MANIFEST_SCHEMA)


def current_sidecars(
    store: ArtifactStore,
    stages: Sequence[str],
    units: Sequence[WorkUnit],
    fingerprints: Mapping[tuple[str, str], str],
    known: Mapping[tuple[str, str], Sidecar] | None = None,
) -> list[Sidecar]:
    """The sidecars on disk that match `fingerprints`, unit by unit, stages in the order given.

    `known` are sidecars already read (by stage and unit id), which are not read again.
    """
    known = known or {}
    found: list[Sidecar] = []
    for unit in units:
        for stage in stages:
            key = (stage, unit.unit_id)
            sidecar = known[key] if key in known else store.read_sidecar(stage, unit.unit_id)
            if sidecar is not None and sidecar.fingerprint == fingerprints.get((stage, unit.unit_id)):
                found.append(sidecar)
    return found


def write_manifest(table: pa.Table, path: Path) -> Path:
    """Write the manifest atomically; a table with another schema is refused."""
    if not table.schema.equals(MANIFEST_SCHEMA, check_metadata=True):
        raise SchemaVersionError(f"manifest table has schema {table.schema}, expected {MANIFEST_SCHEMA}")
    atomic_write(path, lambda handle: pq.write_table(table, handle))
    return path


def read_manifest(path: Path) -> pa.Table:
    """Read a manifest, checking its schema id and version."""
    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    found = (meta.get(b"schema_id", b"?").decode(), meta.get(b"schema_version", b"?").decode())
    if found != (MANIFEST_SCHEMA_ID, str(MANIFEST_SCHEMA_VERSION)):
        raise SchemaVersionError(
            f"{path} is {found[0]} v{found[1]}, this code reads {MANIFEST_SCHEMA_ID} v{MANIFEST_SCHEMA_VERSION}; re-run the pipeline to rewrite it"
        )
    return table
