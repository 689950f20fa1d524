"""schemas.zarr_files writes, file for file and byte for byte, what zarr's own writer writes for the
project's layout, and zarr reads it back; the group writer uses it for every spec."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr
import zarr.codecs

from superflow.schemas import ALL_SPECS, GroupSpec, write_group
from superflow.schemas.errors import SchemaError
from superflow.schemas.groups import ZSTD_LEVEL, chunk_layout
from superflow.schemas.zarr_files import ShardedArrayReader, write_group_json, write_sharded_array
from superflow.synth.random_shards import random_group_data

ATTRS = {"description": "d", "unit": "m", "frame": "lidar", "offsets": "points/offsets"}


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _zarr_array(group: zarr.Group, name: str, data: np.ndarray, chunks: tuple[int, ...], shards: tuple[int, ...],
                names: tuple[str | None, ...], attributes: dict[str, Any] = ATTRS) -> None:
    """The oracle: zarr's own writer with the layout's settings."""
    target = group.create_array(
        name, shape=data.shape, dtype=data.dtype, chunks=chunks, shards=shards,
        compressors=(zarr.codecs.ZstdCodec(level=ZSTD_LEVEL), zarr.codecs.Crc32cCodec()),
        config={"write_empty_chunks": True}, dimension_names=names, attributes=attributes,
    )
    if data.size:
        target[...] = data


def _cases(rng: np.random.Generator) -> list[tuple[np.ndarray, tuple[int, ...] | None]]:
    """(data, chunk rows to force or None for `chunk_layout`'s) covering every stored dtype and the edges."""
    return [
        (rng.normal(size=(7, 3)).astype(np.float32), (3, 3)),  # three chunks, the last one padded
        (rng.normal(size=(6,)).astype(np.float64), (2,)),  # whole chunks
        (rng.normal(size=(5, 2)).astype(np.float16), None),
        (rng.integers(-5, 5, size=(9,)).astype(np.int16), (4,)),
        (rng.integers(-(2**31), 2**31 - 1, size=(11,)).astype(np.int32), (5,)),
        (rng.integers(-(2**40), 2**40, size=(4, 4, 4)).astype(np.int64), (3, 4, 4)),
        (rng.integers(0, 255, size=(13,)).astype(np.uint8), (6,)),  # one byte: no endian in its metadata
        (np.zeros((0, 3), dtype=np.float32), None),  # empty: metadata only
        (np.zeros((4,), dtype=np.int32), (2,)),  # all fill value: still written
        (rng.normal(size=(300_000, 2)).astype(np.float32), None),  # over CHUNK_BYTES: chunk_layout's own split
    ]


def test_each_array_is_the_bytes_zarr_writes(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    oracle = zarr.open_group(tmp_path / "zarr", mode="w", zarr_format=3)
    for i, (data, forced) in enumerate(_cases(rng)):
        chunks, shards = chunk_layout(data.shape, data.itemsize)
        if forced is not None:
            chunks = forced
            shards = (-(-max(1, data.shape[0]) // forced[0]) * forced[0], *chunks[1:])
        names = ("N", *([None] * (data.ndim - 1)))
        _zarr_array(oracle, f"a{i}", data, chunks, shards, names)
        write_sharded_array(tmp_path / "ours" / f"a{i}", data, chunks=chunks, shards=shards, zstd_level=ZSTD_LEVEL,
                            attributes=ATTRS, dimension_names=names)
        theirs, ours = _files(tmp_path / "zarr" / f"a{i}"), _files(tmp_path / "ours" / f"a{i}")
        assert sorted(ours) == sorted(theirs), (data.dtype, data.shape)
        for name in theirs:
            assert ours[name] == theirs[name], (data.dtype, data.shape, name)
        read = zarr.open_array(tmp_path / "ours" / f"a{i}", mode="r")
        np.testing.assert_array_equal(read[...], data)
        assert read.dtype == data.dtype


def test_group_metadata_is_the_bytes_zarr_writes(tmp_path: Path) -> None:
    attrs: dict[str, Any] = {"schema_id": "x", "tokens": ["a", "b"], "n": 3, "f": 0.5, "none": None}
    zarr.open_group(tmp_path / "zarr", mode="w", zarr_format=3, attributes=attrs)
    write_group_json(tmp_path / "ours", attrs)
    assert _files(tmp_path / "ours") == _files(tmp_path / "zarr")


@pytest.mark.parametrize("spec", [s for s in ALL_SPECS if isinstance(s, GroupSpec)], ids=lambda s: s.id)
def test_write_group_matches_zarrs_writer_for_every_spec(spec: GroupSpec, tmp_path: Path) -> None:
    arrays, attrs = random_group_data(spec, np.random.default_rng(5), samples=3)
    path = write_group(tmp_path / "ours", spec, arrays, attrs)
    stored = zarr.open_group(path, mode="r")
    root = zarr.open_group(tmp_path / "zarr", mode="w", zarr_format=3, attributes=stored.attrs.asdict())
    for sub in spec.subgroups:
        group = root.create_group(sub.name, attributes={"description": sub.description})
        for arr in sub.arrays:
            data = arrays[f"{sub.name}/{arr.name}"]
            chunks, shards = chunk_layout(data.shape, data.itemsize)
            _zarr_array(group, arr.name, data, chunks, shards, tuple(d if isinstance(d, str) else None for d in arr.shape),
                        {"description": arr.description, "unit": arr.unit, "frame": arr.frame, "offsets": arr.offsets})
    assert _files(path) == _files(tmp_path / "zarr")


def test_a_layout_that_is_not_one_shard_of_whole_chunks_is_refused(tmp_path: Path) -> None:
    data = np.zeros((10, 3), dtype=np.float32)
    for chunks, shards in (((4, 3), (10, 3)), ((4, 2), (12, 2)), ((4, 3), (8, 3))):
        with pytest.raises(SchemaError, match="shards"):
            write_sharded_array(tmp_path / "a", data, chunks=chunks, shards=shards, zstd_level=3, attributes={},
                                dimension_names=("N", None))
    with pytest.raises(SchemaError, match="numeric"):
        write_sharded_array(tmp_path / "b", np.array(["x"]), chunks=(1,), shards=(1,), zstd_level=3, attributes={},
                            dimension_names=("N",))


def _written(tmp_path: Path, data: np.ndarray, chunk_rows: int) -> Path:
    chunks = (chunk_rows, *data.shape[1:])
    shards = (-(-max(1, data.shape[0]) // chunk_rows) * chunk_rows, *data.shape[1:])
    path = tmp_path / "a"
    write_sharded_array(path, data, chunks=chunks, shards=shards, zstd_level=ZSTD_LEVEL, attributes=ATTRS,
                        dimension_names=("N", *([None] * (data.ndim - 1))))
    return path


@pytest.mark.parametrize("shape,dtype,chunk_rows", [((23, 3), np.float32, 5), ((17,), np.int64, 4), ((9, 2, 2), np.uint8, 9),
                                                    ((0, 3), np.float32, 1)])
def test_the_reader_returns_what_zarr_reads_for_any_rows(tmp_path: Path, shape: tuple[int, ...], dtype: type,
                                                         chunk_rows: int) -> None:
    data = (np.random.default_rng(0).normal(size=shape) * 100).astype(dtype)
    path = _written(tmp_path, data, chunk_rows)
    reader = ShardedArrayReader.open(path)
    assert reader is not None and reader.shape == data.shape and reader.dtype == data.dtype
    theirs = zarr.open_array(path, mode="r")
    n = shape[0]
    for rows in (slice(None), slice(0, 0), slice(2, 3), slice(1, n - 1), slice(chunk_rows - 1, chunk_rows + 1),
                 slice(n - 2, n + 5), slice(-3, None)):
        np.testing.assert_array_equal(reader[rows], theirs[rows])


def test_damage_is_a_corrupt_chunk_error_through_read_rows(tmp_path: Path) -> None:
    from superflow.schemas import SHARD, read_rows
    from superflow.schemas.errors import CorruptChunkError

    data = np.arange(40, dtype=np.float32).reshape(20, 2)
    path = _written(tmp_path, data, 5)
    shard = path / "c" / "0" / "0"
    original = shard.read_bytes()
    for at, message in ((10, "checksum"), (len(original) - 10, "checksum")):  # a chunk, then the index
        damaged = bytearray(original)
        damaged[at] ^= 0xFF
        shard.write_bytes(bytes(damaged))
        with pytest.raises(CorruptChunkError, match=message):
            read_rows(ShardedArrayReader.open(path), "points/xyz", SHARD, str(tmp_path), slice(0, 20))
    shard.write_bytes(original[:30])  # truncated
    with pytest.raises(CorruptChunkError):
        read_rows(ShardedArrayReader.open(path), "points/xyz", SHARD, str(tmp_path), slice(0, 20))
    shard.unlink()
    with pytest.raises(CorruptChunkError):
        read_rows(ShardedArrayReader.open(path), "points/xyz", SHARD, str(tmp_path), slice(0, 20))


def test_an_array_of_another_layout_is_left_to_zarr(tmp_path: Path) -> None:
    group = zarr.open_group(tmp_path / "g", mode="w", zarr_format=3)
    group.create_array("plain", shape=(10,), dtype="int32", chunks=(5,))  # default codecs, no sharding
    assert ShardedArrayReader.open(tmp_path / "g" / "plain") is None
    _zarr_array(group, "two_shards", np.arange(10, dtype=np.int32), (2,), (6,), ("N",))  # our codecs, two shard files
    assert ShardedArrayReader.open(tmp_path / "g" / "two_shards") is None
    assert ShardedArrayReader.open(tmp_path / "nothing") is None
    path = _written(tmp_path, np.zeros((4,), np.int32), 2)
    meta = (path / "zarr.json").read_text().replace('"index_location": "end"', '"index_location": "start"')
    (path / "zarr.json").write_text(meta)
    assert ShardedArrayReader.open(path) is None
