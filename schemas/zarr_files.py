"""The files of a Zarr v3 group in this project's one layout, written straight to disk.

zarr's own writer spends more time in its per-array machinery (metadata objects, an event loop, a codec
pipeline per chunk) than in compression: ~4 ms to create an array and about as long again as Zstd itself
to write one, which made `write` the costliest geometry stage of a run. The layout here is fixed
(`groups.chunk_layout`): one shard file per array holding its chunks along axis 0, each chunk
little-endian bytes -> Zstd -> CRC-32C, the shard index (offset, size) at the end with its own CRC-32C,
every chunk written. For that layout this module writes the same bytes zarr writes (metadata JSON
included; `tests/schemas/test_zarr_files.py` compares the two writers file by file), with one Zstd call
and one checksum per chunk and nothing else, and `ShardedArrayReader` reads rows back the same way
(zarr's per-read machinery cost more than decoding a training sample's chunks). An array of any other
layout is left to zarr.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import google_crc32c
import numpy as np
from numcodecs import Zstd

from superflow.schemas.errors import SchemaError

ZARR_JSON = "zarr.json"
JSON_INDENT = 2  # zarr's default `json_indent`


def write_group_json(path: Path, attributes: Mapping[str, Any]) -> None:
    """A group's folder and its zarr.json."""
    path.mkdir(parents=True, exist_ok=True)
    _write_json(path / ZARR_JSON, {"attributes": dict(attributes), "zarr_format": 3, "node_type": "group"})


def write_sharded_array(path: Path, data: np.ndarray, *, chunks: tuple[int, ...], shards: tuple[int, ...],
                        zstd_level: int, attributes: Mapping[str, Any],
                        dimension_names: Sequence[str | None]) -> None:
    """An array's folder: its zarr.json and (for a non-empty array) its one shard file ``c/0/.../0``.

    Args:
        path: the array's folder (created).
        data: the values (at least one dimension).
        chunks: the inner chunk shape; it spans every axis but the first.
        shards: the shard shape, a whole number of chunks along axis 0 and the array's extent (at least
            1) along the others, so one shard holds the whole array.
        zstd_level: the Zstd compression level of every chunk.
        attributes: the array's attributes.
        dimension_names: one name (or None) per axis.
    """
    problem = _layout_error(data.shape, chunks, shards)
    if problem is None and len(dimension_names) != data.ndim:
        problem = "needs one dimension name per axis"
    if problem is not None:
        raise SchemaError(f"{path}: chunks {chunks} and shards {shards} for shape {data.shape}: {problem}")
    _data_type(data.dtype)  # refuse a type zarr would store otherwise before anything is written
    path.mkdir(parents=True, exist_ok=True)
    _write_json(path / ZARR_JSON, _array_metadata(data, chunks, shards, zstd_level, attributes, dimension_names))
    if data.size == 0:
        return  # zarr stores no shard for an empty array: every read of it is empty
    shard = path.joinpath("c", *("0",) * data.ndim)
    shard.parent.mkdir(parents=True, exist_ok=True)
    with open(shard, "wb") as handle:
        _write_shard(handle, data, chunks[0], shards[0], zstd_level)


def _layout_error(shape: Sequence[int], chunks: Sequence[int], shards: Sequence[int]) -> str | None:
    """What keeps (shape, chunks, shards) from being this layout (one shard of whole chunks along axis 0,
    spanning the other axes), or None."""
    if not shape or len(chunks) != len(shape) or len(shards) != len(shape):
        return "an array needs at least one axis, and one chunk and shard entry per axis"
    if tuple(chunks[1:]) != tuple(shards[1:]) or shards[0] % chunks[0] or shards[0] < shape[0]:
        return "not one shard of whole chunks along axis 0"
    if any(s != max(1, d) for s, d in zip(shards[1:], shape[1:])):
        return "the shards do not span the trailing axes"
    return None


def _write_shard(handle: BinaryIO, data: np.ndarray, rows: int, shard_rows: int, zstd_level: int) -> None:
    """The chunks one after the other, then the index of (offset, size) pairs and its checksum.

    Each chunk goes to the file as soon as it is compressed: holding them all for one write made every
    chunk's output a fresh allocation, whose page faults cost as much as the compression here.
    """
    codec = Zstd(level=zstd_level, checksum=False)
    values = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("<"))
    index: list[int] = []
    offset = 0
    for start in range(0, shard_rows, rows):
        chunk = values[start:start + rows]
        if chunk.shape[0] < rows:  # the last chunk is padded with the fill value (0) to the chunk shape
            padded = np.zeros((rows, *values.shape[1:]), dtype=values.dtype)
            padded[:chunk.shape[0]] = chunk
            chunk = padded
        encoded = codec.encode(chunk)
        handle.write(encoded)
        handle.write(struct.pack("<I", google_crc32c.value(encoded)))
        index += (offset, len(encoded) + 4)
        offset += len(encoded) + 4
    table = struct.pack(f"<{len(index)}Q", *index)
    handle.write(table + struct.pack("<I", google_crc32c.value(table)))


def _array_metadata(data: np.ndarray, chunks: tuple[int, ...], shards: tuple[int, ...], zstd_level: int,
                    attributes: Mapping[str, Any], dimension_names: Sequence[str | None]) -> dict[str, Any]:
    """zarr.json of a sharded array, key for key as zarr writes it."""
    endian = {"name": "bytes"} if data.dtype.itemsize == 1 else {"name": "bytes", "configuration": {"endian": "little"}}
    return {
        "shape": list(data.shape),
        "data_type": _data_type(data.dtype),
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": list(shards)}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0.0 if data.dtype.kind == "f" else (False if data.dtype.kind == "b" else 0),
        "codecs": [{"name": "sharding_indexed", "configuration": {
            "chunk_shape": list(chunks),
            "codecs": [endian, {"name": "zstd", "configuration": {"level": zstd_level, "checksum": False}},
                       {"name": "crc32c"}],
            "index_codecs": [{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "crc32c"}],
            "index_location": "end",
        }}],
        "attributes": dict(attributes),
        "dimension_names": list(dimension_names),
        "zarr_format": 3,
        "node_type": "array",
        "storage_transformers": [],
    }


def _data_type(dtype: np.dtype) -> str:
    if dtype.kind not in "biuf" or (dtype.kind == "f" and dtype.itemsize not in (2, 4, 8)):
        raise SchemaError(f"dtype {dtype} is not one of the numeric types a shard stores")
    return "bool" if dtype.kind == "b" else dtype.name


def _write_json(path: Path, document: Mapping[str, Any]) -> None:
    path.write_bytes(json.dumps(document, allow_nan=True, indent=JSON_INDENT).encode())


class ShardedArrayReader:
    """Rows of one array of this layout read straight from its shard file (zarr's machinery costs ~3 ms
    a read, more than decoding the chunks a training sample needs).

    `reader[rows]` (a slice with step 1) checks the shard index's and every chunk's CRC-32C and raises
    ValueError naming the checksum, or the decode failure, when the bytes on disk are bad, as zarr does.
    """

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: np.dtype, chunk_rows: int, shard_rows: int) -> None:
        self.path, self.shape, self.dtype = path, shape, dtype
        self._chunk_rows, self._chunks = chunk_rows, shard_rows // chunk_rows
        self._index: np.ndarray | None = None
        self._codec = Zstd()

    @classmethod
    def open(cls, path: Path) -> ShardedArrayReader | None:
        """The reader of the array folder `path`, or None when its zarr.json is not exactly this layout."""
        try:
            meta = json.loads((path / ZARR_JSON).read_bytes())
            dtype = np.dtype(meta["data_type"])
            shape, shards = tuple(meta["shape"]), tuple(meta["chunk_grid"]["configuration"]["chunk_shape"])
            chunks = tuple(meta["codecs"][0]["configuration"]["chunk_shape"])
            level = meta["codecs"][0]["configuration"]["codecs"][1]["configuration"]["level"]
            expected = _array_metadata(np.empty((0, *shape[1:]), dtype), chunks, shards, level,
                                       meta["attributes"], meta["dimension_names"])
        except (OSError, ValueError, KeyError, IndexError, TypeError, SchemaError):
            return None
        expected["shape"] = list(shape)
        if meta != expected or _layout_error(shape, chunks, shards) is not None:
            return None
        return cls(path, shape, dtype, chunks[0], shards[0])

    def __getitem__(self, rows: slice) -> np.ndarray:
        start, stop, step = rows.indices(self.shape[0])
        if step != 1:
            raise ValueError(f"{self.path}: rows are read as a slice with step 1, not {step}")
        stop = max(start, stop)
        out = np.empty((stop - start, *self.shape[1:]), dtype=self.dtype)
        if stop == start:
            return out
        index = self._read_index()
        first, last = start // self._chunk_rows, (stop - 1) // self._chunk_rows
        chunk_shape = (self._chunk_rows, *self.shape[1:])
        with open(self._shard, "rb") as handle:
            for chunk in range(first, last + 1):
                offset, size = (int(v) for v in index[chunk])
                handle.seek(offset)
                encoded = handle.read(size)
                if len(encoded) != size or size < 4 or struct.unpack("<I", encoded[-4:])[0] != google_crc32c.value(encoded[:-4]):
                    raise ValueError(f"{self._shard}: chunk {chunk}: stored and computed checksum do not match")
                values = np.frombuffer(self._codec.decode(encoded[:-4]), dtype=self.dtype.newbyteorder("<"))
                if values.size != np.prod(chunk_shape):
                    raise ValueError(f"{self._shard}: chunk {chunk} decodes to {values.size} values, not {np.prod(chunk_shape)}")
                lo = max(start, chunk * self._chunk_rows)
                hi = min(stop, (chunk + 1) * self._chunk_rows)
                base = chunk * self._chunk_rows
                out[lo - start:hi - start] = values.reshape(chunk_shape)[lo - base:hi - base]
        return out

    @property
    def _shard(self) -> Path:
        return self.path.joinpath("c", *("0",) * len(self.shape))

    def _read_index(self) -> np.ndarray:
        """(chunks, 2) offset and size of every chunk, its checksum checked (read once)."""
        if self._index is None:
            width = 16 * self._chunks + 4
            with open(self._shard, "rb") as handle:
                handle.seek(0, 2)
                end = handle.tell()
                if end < width:
                    raise ValueError(f"{self._shard}: {end} bytes, shorter than its shard index")
                handle.seek(end - width)
                table = handle.read(width)
            if struct.unpack("<I", table[-4:])[0] != google_crc32c.value(table[:-4]):
                raise ValueError(f"{self._shard}: shard index: stored and computed checksum do not match")
            index = np.frombuffer(table[:-4], dtype="<u8").reshape(self._chunks, 2)
            missing = index == np.iinfo(np.uint64).max  # zarr's mark of a chunk never written
            if bool(missing.any()) or bool(((index[:, 0] + index[:, 1]) > end - width).any()):
                raise ValueError(f"{self._shard}: a chunk is missing or lies outside the file")
            self._index = index
        return self._index
