"""Chunk integrity: every chunk is checksummed and present, and damage is one clear error."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr

from superflow.schemas import SHARD, CorruptChunkError, open_group, read_rows, verify_group, write_group


def _chunk_file(path: Path, key: str) -> Path:
    files = [p for p in (path / key / "c").rglob("*") if p.is_file()]
    assert len(files) == 1, files  # one zarr shard file per array
    return files[0]


def _flip_middle(file: Path, count: int = 4) -> None:
    data = bytearray(file.read_bytes())
    middle = len(data) // 3  # inside the chunk data, before the shard index at the end
    for i in range(count):
        data[middle + i] ^= 0xFF
    file.write_bytes(bytes(data))


@pytest.fixture
def written(tmp_path: Path, shard_data: tuple[dict[str, np.ndarray], dict[str, Any]]) -> Path:
    arrays, attrs = shard_data
    arrays = dict(arrays)
    # One all-zero array: zarr would skip its chunk unless empty chunks are written.
    arrays["points/ring"] = np.zeros_like(arrays["points/ring"])
    return write_group(tmp_path / "shard.zarr", SHARD, arrays, attrs)


def test_every_chunk_is_checksummed_and_stored(written: Path) -> None:
    group = open_group(written, SHARD)
    for key, _ in SHARD.arrays():
        codecs = [c.to_dict()["name"] for c in group[key].compressors]
        assert codecs == ["zstd", "crc32c"], key
        assert group[key].nchunks_initialized == group[key].nchunks, key
    assert not np.any(group["points/ring"][...])  # all zeros, but stored: no gap in the chunk grid


@pytest.mark.parametrize("key", ["features/pooled", "dense/xyz", "points/xyz"])
def test_flipped_bytes_are_a_corrupt_chunk_naming_shard_and_array(written: Path, key: str) -> None:
    _flip_middle(_chunk_file(written, key))
    group = open_group(written, SHARD)  # metadata and offsets are intact
    with pytest.raises(CorruptChunkError, match=rf"{written}: array {key} has a corrupt chunk: rows .* fails its CRC-32C checksum.*--stage write"):
        read_rows(group[key], key, SHARD, str(written))
    with pytest.raises(CorruptChunkError, match=rf"array {key} has a corrupt chunk"):
        verify_group(group, SHARD, str(written))


def test_plain_zarr_read_of_a_flipped_chunk_fails_instead_of_returning_garbage(written: Path) -> None:
    _flip_middle(_chunk_file(written, "features/pooled"))
    with pytest.raises(ValueError, match="checksum"):
        zarr.open_group(written, mode="r")["features/pooled"][...]


def test_a_missing_chunk_file_is_an_error_not_fill_values(written: Path) -> None:
    _chunk_file(written, "features/pooled").unlink()
    with pytest.raises(CorruptChunkError, match=r"array features/pooled has 0 of its \d+ chunks on disk"):
        open_group(written, SHARD)


def test_a_damaged_offsets_array_is_caught_on_open(written: Path) -> None:
    _flip_middle(_chunk_file(written, "points/offsets"), count=2)
    with pytest.raises(CorruptChunkError, match="array points/offsets has a corrupt chunk"):
        open_group(written, SHARD)


def test_a_chunk_file_truncated_to_nothing_is_an_error(written: Path) -> None:
    _chunk_file(written, "dense/xyz").write_bytes(b"")
    with pytest.raises(CorruptChunkError, match=r"array dense/xyz has an empty chunk file"):
        open_group(written, SHARD)


@pytest.mark.parametrize("damage", ["index", "truncate"])
def test_a_damaged_shard_index_or_a_truncated_file_is_a_corrupt_chunk(written: Path, damage: str) -> None:
    chunk = _chunk_file(written, "features/pooled")
    data = bytearray(chunk.read_bytes())
    if damage == "index":
        data[-6] ^= 0xFF  # inside the shard index, which carries its own checksum
    else:
        data = data[: len(data) // 2]
    chunk.write_bytes(bytes(data))
    with pytest.raises(CorruptChunkError, match="array features/pooled has a corrupt chunk"):
        read_rows(open_group(written, SHARD)["features/pooled"], "features/pooled", SHARD, str(written))
