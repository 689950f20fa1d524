"""Write and read Parquet tables that match a `TableSpec`, validated on both sides.

The writer stores the schema id and version in the Parquet key-value metadata and refuses data that does
not match the declaration; the reader checks id and version first (SchemaVersionError, with the stage to
re-run), then columns, types and nulls (SchemaError naming the column).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ArtifactNotFoundError, SchemaError
from superflow.schemas.spec import (
    PARQUET_ID_KEY,
    PARQUET_VERSION_KEY,
    ColumnSpec,
    TableSpec,
    check_identity,
)

logger = logging.getLogger(__name__)

TableData = pa.Table | Mapping[str, Any]


def write_table(path: str | os.PathLike[str], spec: TableSpec, data: TableData) -> Path:
    """Validate `data` against `spec` and write it atomically as a zstd-compressed Parquet file.

    `data` is a pyarrow Table or a mapping column name -> values (numpy array, list, or pyarrow array).
    A numpy array must already have the column's dtype (no silent casts); a fixed-size-list column takes
    an (R, k) array or any (R, ...) array with k values per row, flattened row-major (so a (R, 4, 4)
    transform stack fits a fixed_size_list<float64>[16]). Returns the final path.
    """
    path = Path(path)
    where = str(path)
    table = _to_arrow(spec, data, where)
    validate_table(table, spec, where)
    table = pa.Table.from_arrays([table[c.name] for c in spec.columns], schema=spec.arrow_schema())
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    logger.info("wrote %s (%s v%d, %d rows)", path, spec.id, spec.version, table.num_rows)
    return path


def check_table_file(path: str | os.PathLike[str], spec: TableSpec) -> pa.Schema:
    """Check a Parquet file's schema id, version, columns and types without reading its data."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactNotFoundError(f"{path}: no such Parquet file ({spec.id}); {spec.rerun_hint()}")
    schema = pq.read_schema(path)
    meta = schema.metadata or {}
    found_id = meta.get(PARQUET_ID_KEY.encode())
    found_version = meta.get(PARQUET_VERSION_KEY.encode())
    check_identity(
        found_id.decode() if found_id is not None else None,
        found_version.decode() if found_version is not None else None,
        spec,
        str(path),
    )
    _check_fields(schema, spec, str(path))
    return schema


def read_table(
    path: str | os.PathLike[str], spec: TableSpec, *, columns: Sequence[str] | None = None
) -> pa.Table:
    """Open a Parquet file of `spec`, check it, and return it (all columns, or `columns` in that order)."""
    for name in columns or ():
        spec.column(name)
    check_table_file(path, spec)
    table = pq.read_table(path, columns=list(columns) if columns is not None else None)
    for name in table.column_names:
        _check_values(table[name], spec.column(name), str(path))
    return table


def read_tables(paths: Sequence[str | os.PathLike[str]], spec: TableSpec) -> pa.Table:
    """Read several files of one spec (for example per-worker manifests) as one table, checking each.

    A file of another schema id or version is an error, never silently dropped or cast.
    """
    tables = [read_table(p, spec) for p in paths]
    if not tables:
        return spec.arrow_schema().empty_table()
    return pa.concat_tables(tables)


def validate_table(table: pa.Table, spec: TableSpec, where: str) -> None:
    """Raise SchemaError (naming the column) if `table` has missing/extra columns, wrong types or nulls."""
    _check_fields(table.schema, spec, where)
    for col in spec.columns:
        _check_values(table[col.name], col, where)


def _check_fields(schema: pa.Schema, spec: TableSpec, where: str) -> None:
    declared = [c.name for c in spec.columns]
    found = list(schema.names)
    missing = [n for n in declared if n not in found]
    extra = [n for n in found if n not in declared]
    if missing:
        raise SchemaError(f"{where}: missing column(s) {missing} declared by {spec.id} v{spec.version}")
    if extra:
        raise SchemaError(f"{where}: undeclared column(s) {extra}; add them to the {spec.id} spec first")
    for col in spec.columns:
        got = schema.field(col.name).type
        if got != col.type:
            raise SchemaError(f"{where}: column {col.name!r} has type {got}, {spec.id} declares {col.type}")


def _check_values(values: pa.ChunkedArray | pa.Array, col: ColumnSpec, where: str) -> None:
    if not col.nullable and values.null_count:
        raise SchemaError(
            f"{where}: column {col.name!r} is not nullable but holds {values.null_count} null(s)"
        )
    if pa.types.is_fixed_size_list(col.type) and len(values):
        flat = pc.list_flatten(values)
        if flat.null_count:
            raise SchemaError(f"{where}: column {col.name!r} holds null list elements")
    if col.choices and len(values):
        _check_choices(values, col, where)


def _check_choices(values: pa.ChunkedArray | pa.Array, col: ColumnSpec, where: str) -> None:
    exact = {c for c in col.choices if not c.endswith("*")}
    prefixes = tuple(c[:-1] for c in col.choices if c.endswith("*"))
    for value in pc.unique(values).to_pylist():
        if value is None or value in exact or (prefixes and value.startswith(prefixes)):
            continue
        raise SchemaError(f"{where}: column {col.name!r} holds {value!r}; allowed: {list(col.choices)}")


def _to_arrow(spec: TableSpec, data: TableData, where: str) -> pa.Table:
    """Turn a mapping of column values into a Table, converting each column to its declared type."""
    if isinstance(data, pa.Table):
        return data
    arrays: dict[str, pa.Array] = {}
    for name, values in data.items():
        try:
            col = spec.column(name)
        except SchemaError:
            raise SchemaError(
                f"{where}: undeclared column {name!r}; add it to the {spec.id} spec first"
            ) from None
        arrays[name] = _column_to_arrow(col, values, where)
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise SchemaError(f"{where}: columns have different lengths {lengths}")
    return pa.table(arrays)


def _column_to_arrow(col: ColumnSpec, values: Any, where: str) -> pa.Array:
    if isinstance(values, pa.Array | pa.ChunkedArray):
        return values
    if isinstance(values, np.ndarray):
        values = _numpy_column(col, values, where)
        if isinstance(values, pa.Array):
            return values
    try:
        inferred = pa.array(values)
        if pa.types.is_null(inferred.type):  # all None: let the null check report it if not nullable
            return pa.array(values, type=col.type)
        got, want = _kind(inferred.type), _kind(col.type)
        # pyarrow would truncate 1.5 to 1 or parse "7" as 7 when converting directly; refuse kind changes.
        if got != want and (got, want) != ("int", "float"):
            raise SchemaError(
                f"{where}: column {col.name!r} is declared {col.type} but got {inferred.type} values"
            )
        return inferred.cast(col.type)  # a safe cast: overflow and wrong list lengths raise
    except (pa.ArrowInvalid, pa.ArrowTypeError, pa.ArrowNotImplementedError, TypeError, ValueError) as exc:
        raise SchemaError(f"{where}: column {col.name!r} cannot be stored as {col.type}: {exc}") from exc


def _kind(t: pa.DataType) -> str:
    """A coarse kind used to tell a safe widening cast (int64 -> int32 in range) from a lossy one."""
    for kind, test in (
        ("int", pa.types.is_integer),
        ("float", pa.types.is_floating),
        ("bool", pa.types.is_boolean),
        ("str", pa.types.is_string),
        ("list", lambda x: pa.types.is_list(x) or pa.types.is_fixed_size_list(x)),
    ):
        if test(t):
            return kind
    return str(t)


def _numpy_column(col: ColumnSpec, values: np.ndarray, where: str) -> np.ndarray | pa.Array:
    """Refuse silent numeric casts; build fixed-size lists from a stack of rows."""
    if pa.types.is_fixed_size_list(col.type):
        size = col.type.list_size
        item = np.dtype(col.type.value_type.to_pandas_dtype())
        # An explicit width, not -1: numpy cannot infer -1 for zero rows.
        rows = values.reshape(len(values), math.prod(values.shape[1:])) if values.ndim >= 2 else values
        if rows.ndim != 2 or rows.shape[1] != size or rows.dtype != item:
            raise SchemaError(
                f"{where}: column {col.name!r} needs (R, {size}) {item} values, "
                f"got {values.shape} {values.dtype}"
            )
        return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(rows).ravel()), size)
    if pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_boolean(col.type):
        expected = np.dtype(col.type.to_pandas_dtype())
        if values.dtype != expected:
            raise SchemaError(
                f"{where}: column {col.name!r} is declared {col.type} but got numpy {values.dtype}; "
                f"cast explicitly with .astype(np.{expected})"
            )
    return values
