"""The schema machinery: frozen dataclasses that declare an artifact's columns, arrays and attributes.

A spec is declared once in code (see `superflow.schemas.shards`) and never inferred from data. Every
artifact carries a schema `id` and an integer `version`; bump the version whenever a reader written for
the old declaration would misread the new one (a renamed column, a new array, another dtype or frame).

Shapes use symbolic dims: a name such as "N" (resolved from the data, and required to agree across every
array that uses it), a literal int, or "NAME+k" (for example "S+1", the length of an offsets array).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from superflow.schemas.errors import SchemaError, SchemaVersionError

Dim = int | str

# Parquet key-value metadata keys (bytes in the file); namespaced because pandas/pyarrow add their own.
PARQUET_ID_KEY = "superflow.schema_id"
PARQUET_VERSION_KEY = "superflow.schema_version"
# Zarr group attribute names. The writer adds them; callers never pass them.
ZARR_ID_ATTR = "schema_id"
ZARR_VERSION_ATTR = "schema_version"

_DIM_RE = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:\+(?P<plus>\d+))?$")
ATTR_KINDS = ("str", "int", "str_list")


def parse_dim(dim: Dim) -> tuple[str | None, int]:
    """Split a dim into (symbol, constant): 6 -> (None, 6); "N" -> ("N", 0); "S+1" -> ("S", 1)."""
    if isinstance(dim, int):
        return None, dim
    match = _DIM_RE.match(dim)
    if match is None:
        raise SchemaError(f"dim {dim!r} is neither an int, a name, nor NAME+int; fix the spec declaration")
    return match["name"], int(match["plus"] or 0)


def format_shape(shape: tuple[Dim, ...]) -> str:
    """Render a shape for messages and docs: ("N", 3) -> "(N, 3)"; ("S+1",) -> "(S+1,)"."""
    inner = ", ".join(str(d) for d in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


@dataclass(frozen=True)
class DimSpec:
    """A symbolic dimension of a group, with its meaning (shown in the generated docs)."""

    name: str
    description: str


@dataclass(frozen=True)
class ColumnSpec:
    """One Parquet column.

    `choices` lists the allowed string values; an entry ending in "*" allows any value with that prefix
    (for example "quarantined:*"). Empty means unconstrained.
    """

    name: str
    type: pa.DataType
    description: str
    nullable: bool = False
    unit: str = ""
    frame: str = ""
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class ArraySpec:
    """One Zarr array inside a sub-group.

    `offsets` names (as "subgroup/array") the int64 (S+1,) array that splits this array's first dim into
    samples: sample i owns rows offsets[i]:offsets[i+1]. `indexes` names an offsets array whose per-sample
    rows this array's values point into (a sample-local row id; -1 allowed only if `value_range` starts
    at -1). `equal_to` makes an offsets array a required copy of another. `value_range` is inclusive and
    checked on write; `below` (a dim, or NAME+k) bounds the values from above by the data's own size,
    exclusive, also on write: `below="C"` for a camera index 0..C-1, `below="K+1"` for a label 0..K.
    """

    name: str
    dtype: str
    shape: tuple[Dim, ...]
    description: str
    unit: str = ""
    frame: str = ""
    offsets: str = ""
    indexes: str = ""
    equal_to: str = ""
    value_range: tuple[float, float] | None = None
    below: str = ""

    def __post_init__(self) -> None:
        try:
            np.dtype(self.dtype)  # a typo in a dtype fails at import, not at the first write
        except TypeError as exc:
            raise SchemaError(f"array {self.name!r}: unknown dtype {self.dtype!r}") from exc
        for dim in (*self.shape, *((self.below,) if self.below else ())):
            parse_dim(dim)


@dataclass(frozen=True)
class SubgroupSpec:
    """A Zarr sub-group: arrays that share one sample indexing (usually one offsets array)."""

    name: str
    description: str
    arrays: tuple[ArraySpec, ...]


@dataclass(frozen=True)
class AttrSpec:
    """A required group attribute.

    kind "str" | "int" | "str_list". With `dim`, a "str_list" must have that length and an "int" must
    equal that dim (for example feature_dim == E); a dim no array has is given by the attribute itself
    (the classes K of `class_names`). With `length` > 0, a "str_list" must have exactly that many entries.
    With `choices`, a "str" must be one of them.
    """

    name: str
    kind: str
    description: str
    dim: str = ""
    length: int = 0
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in ATTR_KINDS:
            raise SchemaError(f"attr {self.name!r}: kind {self.kind!r} is not one of {ATTR_KINDS}")
        if self.choices and self.kind != "str":
            raise SchemaError(f"attr {self.name!r}: choices apply to a str attr, not to kind {self.kind!r}")


@dataclass(frozen=True)
class _ArtifactBase:
    """Fields every artifact spec has. `path` is the artifact's place in the output layout."""

    id: str
    version: int
    produced_by: str
    path: str
    description: str

    def rerun_hint(self) -> str:
        """The sentence that tells a user how to rebuild this artifact."""
        return (
            f"re-run the '{self.produced_by}' stage: "
            f"superflow-pipeline run --stage {self.produced_by} --force"
        )


@dataclass(frozen=True)
class TableSpec(_ArtifactBase):
    """A Parquet table: ordered columns, schema id and version stored in the key-value metadata."""

    columns: tuple[ColumnSpec, ...] = field(default=())

    def __post_init__(self) -> None:
        names = [c.name for c in self.columns]
        if len(set(names)) != len(names):
            raise SchemaError(f"table spec {self.id}: duplicate column names in {names}")

    def arrow_schema(self) -> pa.Schema:
        """The exact pyarrow schema, metadata included, that files of this spec carry."""
        fields = [pa.field(c.name, c.type, nullable=c.nullable) for c in self.columns]
        metadata = {PARQUET_ID_KEY: self.id, PARQUET_VERSION_KEY: str(self.version)}
        return pa.schema(fields, metadata=metadata)

    def column(self, name: str) -> ColumnSpec:
        """The column called `name`; SchemaError if the spec has none."""
        for col in self.columns:
            if col.name == name:
                return col
        raise SchemaError(f"table spec {self.id} has no column {name!r}")


@dataclass(frozen=True)
class GroupSpec(_ArtifactBase):
    """A Zarr v3 group of sub-groups of arrays, with required attributes and declared symbolic dims."""

    dims: tuple[DimSpec, ...] = field(default=())
    subgroups: tuple[SubgroupSpec, ...] = field(default=())
    attrs: tuple[AttrSpec, ...] = field(default=())

    def __post_init__(self) -> None:
        _check_group_declaration(self)

    def arrays(self) -> Iterator[tuple[str, ArraySpec]]:
        """Every array as ("subgroup/name", spec), in declaration order."""
        for sub in self.subgroups:
            for arr in sub.arrays:
                yield f"{sub.name}/{arr.name}", arr

    def array(self, path: str) -> ArraySpec:
        """The array at "subgroup/name"; SchemaError if the spec has none."""
        for key, arr in self.arrays():
            if key == path:
                return arr
        raise SchemaError(f"group spec {self.id} has no array {path!r}")

    def offsets_paths(self) -> tuple[str, ...]:
        """Paths of every array that some other array uses as its `offsets`."""
        seen: dict[str, None] = {}
        for _, arr in self.arrays():
            if arr.offsets:
                seen[arr.offsets] = None
        return tuple(seen)


def _check_group_declaration(spec: GroupSpec) -> None:
    """Catch a mis-declared group at import time: unknown dims, dangling references, bad offsets."""
    paths = [p for p, _ in spec.arrays()]
    if len(set(paths)) != len(paths):
        raise SchemaError(f"group spec {spec.id}: duplicate array paths in {paths}")
    declared = {d.name for d in spec.dims}
    for path, arr in spec.arrays():
        for dim in arr.shape:
            name, _ = parse_dim(dim)
            if name is not None and name not in declared:
                raise SchemaError(f"group spec {spec.id}: {path} uses undeclared dim {name!r}")
        below, _ = parse_dim(arr.below) if arr.below else (None, 0)
        if below is not None and below not in declared:
            raise SchemaError(f"group spec {spec.id}: {path} is bounded by undeclared dim {below!r}")
        for ref in (arr.offsets, arr.indexes, arr.equal_to):
            if ref and ref not in paths:
                raise SchemaError(f"group spec {spec.id}: {path} refers to unknown array {ref!r}")
    offsets_paths = spec.offsets_paths()
    for path, arr in spec.arrays():
        if arr.equal_to and path not in offsets_paths:
            raise SchemaError(f"group spec {spec.id}: {path} has equal_to but is not an offsets array")
        if arr.indexes and (arr.indexes not in offsets_paths or not arr.offsets):
            raise SchemaError(f"group spec {spec.id}: {path} indexes must name an offsets array")
    for path in offsets_paths:
        arr = spec.array(path)
        if arr.dtype != "int64" or len(arr.shape) != 1 or parse_dim(arr.shape[0])[1] != 1:
            raise SchemaError(f"group spec {spec.id}: offsets array {path} must be int64 of shape (X+1,)")
    for attr in spec.attrs:
        if attr.dim and attr.dim not in declared:
            raise SchemaError(f"group spec {spec.id}: attr {attr.name} uses undeclared dim {attr.dim!r}")


ArtifactSpec = TableSpec | GroupSpec


def check_identity(found_id: object, found_version: object, spec: ArtifactSpec, where: str) -> None:
    """Refuse an artifact written under another schema id or version, saying how to rebuild it.

    `where` names the file (for example the path of the Parquet file or Zarr group).
    """
    expected = f"{spec.id} v{spec.version}"
    if found_id is None and found_version is None:
        found = "no SuperFlow schema id (not written by superflow.schemas, or written before versioning)"
    else:
        found = f"{found_id} v{found_version}"
    if found_id == spec.id and str(found_version) == str(spec.version):
        return
    raise SchemaVersionError(
        f"{where}: found schema {found}, this code expects {expected}; {spec.rerun_hint()}"
    )
