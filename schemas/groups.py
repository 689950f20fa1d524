"""Write and open Zarr v3 groups that match a `GroupSpec`, validated on both sides.

Layout on disk: one group, one sub-group per `SubgroupSpec`, one array per `ArraySpec`. Each array is
Zstd-compressed in chunks of about `CHUNK_BYTES` rows and stored with zarr v3 sharding as a single shard
file, so a training shard is a few dozen files rather than thousands of chunk files; the pipeline caps
shard sizes, which keeps one shard file per array small enough to write in one go. The files are
written by `zarr_files` (the bytes zarr writes for this layout, without its per-array machinery) and
read by zarr, or by `zarr_files` where row reads must be cheap (`row_source`).

Integrity: every chunk carries a CRC-32C of its compressed bytes (zarr v3's `crc32c` codec; the shard
index has its own), so a flipped byte fails the read instead of decoding to garbage. Empty chunks are
written too (`write_empty_chunks`), so every chunk of the grid exists on disk and a missing one is an
error (`CorruptChunkError`) instead of zarr's silent fill value. `read_rows` turns any decode failure
into one `CorruptChunkError` naming the group and the array; `verify_group` reads every chunk.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import zarr
import zarr.errors

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ArtifactNotFoundError, CorruptChunkError, SchemaError
from superflow.schemas.group_checks import (
    check_attrs,
    check_dtype,
    check_members,
    check_offsets,
    check_values,
    resolve_dims,
)
from superflow.schemas.zarr_files import ShardedArrayReader, write_group_json, write_sharded_array
from superflow.schemas.spec import ZARR_ID_ATTR, ZARR_VERSION_ATTR, ArraySpec, GroupSpec, check_identity

logger = logging.getLogger(__name__)

CHUNK_BYTES = 1 << 20  # ~1 MiB uncompressed: small enough that reading one sample decodes little extra
ZSTD_LEVEL = 3
OPEN_MODES = ("r", "r+")


def write_group(
    path: str | os.PathLike[str],
    spec: GroupSpec,
    arrays: Mapping[str, np.ndarray],
    attrs: Mapping[str, Any],
) -> Path:
    """Validate and atomically write a Zarr v3 group of `spec`.

    `arrays` maps "subgroup/name" to numpy arrays of exactly the declared dtype; `attrs` holds every
    declared attribute (the schema id and version are added here, never passed). All checks, value
    checks included, run before anything touches the disk. Returns the final path.
    """
    path = Path(path)
    where = str(path)
    reserved = {ZARR_ID_ATTR, ZARR_VERSION_ATTR} & set(attrs)
    if reserved:
        raise SchemaError(f"{where}: attributes {sorted(reserved)} are set by write_group, not by callers")
    check_members(set(arrays), spec, where)
    for key, arr in spec.arrays():
        if not isinstance(arrays[key], np.ndarray):
            raise SchemaError(f"{where}: array {key} must be a numpy array, got {type(arrays[key]).__name__}")
        check_dtype(key, arr, arrays[key].dtype, where)
    shapes = {key: arrays[key].shape for key, _ in spec.arrays()}
    dims = resolve_dims(spec, shapes, where)
    check_offsets(spec, {p: arrays[p] for p in spec.offsets_paths()}, shapes, where)
    clean_attrs = _jsonable(attrs)
    dims = check_attrs(clean_attrs, spec, dims, where)
    check_values(spec, arrays, where, dims)
    group_attrs = {ZARR_ID_ATTR: spec.id, ZARR_VERSION_ATTR: spec.version, **clean_attrs}
    with atomic_path(path) as tmp:
        _write_tree(tmp, spec, arrays, group_attrs)
    logger.info("wrote %s (%s v%d, dims %s)", path, spec.id, spec.version, dims)
    return path


def open_group(path: str | os.PathLike[str], spec: GroupSpec, *, mode: str = "r") -> zarr.Group:
    """Open a Zarr group of `spec` after checking id, version, members, dtypes, dims, offsets and attrs.

    Only metadata and the small offsets arrays are read. `mode` is "r" or "r+" ("r+" allows edits in
    place, which are not atomic: prefer rewriting the group).
    """
    if mode not in OPEN_MODES:
        raise ValueError(f"mode must be one of {OPEN_MODES}, got {mode!r}")
    path = Path(path)
    where = str(path)
    if not path.is_dir():
        raise ArtifactNotFoundError(f"{where}: no such Zarr group ({spec.id}); {spec.rerun_hint()}")
    try:
        group = zarr.open_group(path, mode=mode, zarr_format=3)
    except (zarr.errors.GroupNotFoundError, FileNotFoundError) as exc:
        raise SchemaError(f"{where}: not a Zarr v3 group ({exc}); {spec.rerun_hint()}") from exc
    attrs = group.attrs.asdict()
    check_identity(attrs.get(ZARR_ID_ATTR), attrs.get(ZARR_VERSION_ATTR), spec, where)
    found = dict(group.members(max_depth=None))
    declared_groups = {sub.name for sub in spec.subgroups}
    stray = sorted(k for k, v in found.items() if isinstance(v, zarr.Group) and k not in declared_groups)
    if stray:
        raise SchemaError(f"{where}: undeclared sub-group(s) {stray}; add them to the {spec.id} spec first")
    check_members({k for k, v in found.items() if isinstance(v, zarr.Array)}, spec, where)
    for key, arr in spec.arrays():
        check_dtype(key, arr, found[key].dtype, where)
    shapes = {key: tuple(found[key].shape) for key, _ in spec.arrays()}
    dims = resolve_dims(spec, shapes, where)
    for key, _ in spec.arrays():
        check_chunks_present(found[key], key, spec, where)
    check_offsets(spec, {p: read_rows(found[p], p, spec, where) for p in spec.offsets_paths()}, shapes, where)
    check_attrs(attrs, spec, dims, where)
    return group


def check_chunks_present(array: zarr.Array, key: str, spec: GroupSpec, where: str) -> None:
    """Refuse an array whose chunk grid is not fully on disk (zarr would read the gap as fill values).

    Only the store listing is read. Every chunk is written, empty ones included, so any gap is damage.
    """
    expected, stored = array.nchunks, array.nchunks_initialized
    if stored != expected:
        raise CorruptChunkError(
            f"{where}: array {key} has {stored} of its {expected} chunks on disk (a chunk file is missing); "
            f"the file is damaged on disk: {spec.rerun_hint()}"
        )
    # zarr reads an empty (truncated to 0 bytes) shard file as "no chunks" and returns fill values.
    chunk_dir = Path(where) / key / "c"
    empty = sorted(p for p in chunk_dir.rglob("*") if p.is_file() and p.stat().st_size == 0) if chunk_dir.is_dir() else []
    if empty:
        raise CorruptChunkError(
            f"{where}: array {key} has an empty chunk file ({empty[0]}); the file is damaged on disk: "
            f"{spec.rerun_hint()}"
        )


def row_source(group: zarr.Group, path: Path, key: str) -> zarr.Array | ShardedArrayReader:
    """Array `key` of a group opened from `path`, for `read_rows`: read straight from its files when it
    has the layout `write_group` writes (~3 ms less a read than zarr's machinery), else zarr's array."""
    return ShardedArrayReader.open(path / key) or group[key]


def read_rows(array: zarr.Array | ShardedArrayReader, key: str, spec: GroupSpec, where: str, rows: slice = slice(None)) -> np.ndarray:
    """`array[rows]`, with a chunk that fails its checksum or does not decode reported as one
    `CorruptChunkError` naming the group (`where`) and the array (`key`)."""
    try:
        return np.asarray(array[rows])
    except (ValueError, RuntimeError, OSError) as exc:
        # zarr raises ValueError for a checksum mismatch (of a chunk or of the shard index), numcodecs
        # RuntimeError for undecodable Zstd data: all mean the bytes on disk are bad.
        first = str(exc).splitlines()[0] if str(exc) else ""
        what = "fails its CRC-32C checksum" if "checksum" in first else f"does not decode ({type(exc).__name__}: {first})"
        raise CorruptChunkError(
            f"{where}: array {key} has a corrupt chunk: rows {_rows_text(rows, array.shape[0])} {what}; "
            f"the file is damaged on disk: {spec.rerun_hint()}"
        ) from exc


def verify_group(group: zarr.Group, spec: GroupSpec, where: str) -> dict[str, np.ndarray]:
    """Every array of an opened group, read in full, so every chunk's checksum is checked.

    Raises CorruptChunkError for the first array with a missing or corrupt chunk.
    """
    out: dict[str, np.ndarray] = {}
    for key, _ in spec.arrays():
        check_chunks_present(group[key], key, spec, where)
        out[key] = read_rows(group[key], key, spec, where)
    return out


def _rows_text(rows: slice, length: int) -> str:
    start, stop, _ = rows.indices(length)
    return f"{start}:{stop}"


def group_dims(group: zarr.Group, spec: GroupSpec) -> dict[str, int]:
    """The sizes of `spec`'s symbolic dims in an opened group, e.g. {"S": 40, "N": 1_200_000, ...}."""
    return resolve_dims(spec, {key: tuple(group[key].shape) for key, _ in spec.arrays()}, str(group.store))


def sample_slice(offsets: np.ndarray, index: int) -> slice:
    """The rows sample `index` owns in the arrays that `offsets` (int64, (S+1,)) indexes."""
    if not 0 <= index < len(offsets) - 1:
        raise IndexError(f"sample index {index} outside 0..{len(offsets) - 2}")
    return slice(int(offsets[index]), int(offsets[index + 1]))


def chunk_layout(shape: tuple[int, ...], itemsize: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(chunks, shards) for an array: ~CHUNK_BYTES chunks along axis 0, one shard spanning them all."""
    # A chunk cannot have a zero-sized axis; a one-row chunk of an empty array simply stores nothing.
    safe = tuple(max(1, s) for s in shape)
    row_bytes = itemsize * math.prod(safe[1:])
    rows = max(1, min(safe[0], CHUNK_BYTES // row_bytes))
    chunks = (rows, *safe[1:])
    # The shard shape must be a multiple of the chunk shape, so round the length up.
    shards = (math.ceil(safe[0] / rows) * rows, *safe[1:])
    return chunks, shards


def _write_tree(
    root_path: Path, spec: GroupSpec, arrays: Mapping[str, np.ndarray], attrs: dict[str, Any]
) -> None:
    write_group_json(root_path, attrs)
    for sub in spec.subgroups:
        write_group_json(root_path / sub.name, {"description": sub.description})
        for arr in sub.arrays:
            _write_array(root_path / sub.name / arr.name, arr, arrays[f"{sub.name}/{arr.name}"])


def _write_array(path: Path, arr: ArraySpec, data: np.ndarray) -> None:
    chunks, shards = chunk_layout(data.shape, data.itemsize)
    # Each array describes itself, so a bare zarr reader sees meaning, unit and frame too.
    attributes = {
        "description": arr.description, "unit": arr.unit, "frame": arr.frame, "offsets": arr.offsets
    }
    # The checksum covers the compressed bytes, so it is checked before Zstd sees them.
    write_sharded_array(path, data, chunks=chunks, shards=shards, zstd_level=ZSTD_LEVEL, attributes=attributes,
                        dimension_names=tuple(d if isinstance(d, str) else None for d in arr.shape))


def _jsonable(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """Tuples become lists and numpy scalars Python scalars, so attributes round-trip through JSON."""
    out: dict[str, Any] = {}
    for key, value in attrs.items():
        if isinstance(value, tuple | list):
            value = [v.item() if isinstance(v, np.generic) else v for v in value]
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out
