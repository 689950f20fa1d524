"""Every artifact in ALL_SPECS survives write -> read unchanged, with its schema id and version."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zarr

from superflow.schemas import (
    ALL_SPECS,
    SHARD,
    GroupSpec,
    TableSpec,
    group_dims,
    open_group,
    read_table,
    sample_slice,
    write_group,
    write_table,
)
from superflow.synth.random_shards import random_group_data, random_table_data


@pytest.mark.parametrize("spec", ALL_SPECS, ids=lambda s: s.id)
def test_every_spec_round_trips(
    spec: TableSpec | GroupSpec, tmp_path: Path, rng: np.random.Generator
) -> None:
    path = tmp_path / spec.path.format(index=7)
    if isinstance(spec, TableSpec):
        data = random_table_data(spec, rng, rows=6)
        write_table(path, spec, data)
        table = read_table(path, spec)
        assert table.column_names == [c.name for c in spec.columns]
        for col in spec.columns:
            expected = data[col.name]
            if isinstance(expected, np.ndarray):
                expected = expected.tolist()
            assert table[col.name].to_pylist() == expected, col.name
        meta = pq.read_schema(path).metadata
        assert meta[b"superflow.schema_id"] == spec.id.encode()
        assert meta[b"superflow.schema_version"] == str(spec.version).encode()
    else:
        arrays, attrs = random_group_data(spec, rng, samples=4)
        write_group(path, spec, arrays, attrs)
        group = open_group(path, spec)
        for key, values in arrays.items():
            stored = group[key]
            assert stored.dtype == values.dtype, key
            np.testing.assert_array_equal(stored[...], values, err_msg=key)
        stored_attrs = group.attrs.asdict()
        assert stored_attrs["schema_id"] == spec.id
        assert stored_attrs["schema_version"] == spec.version
        for name, value in attrs.items():
            assert stored_attrs[name] == value, name


def test_shard_dims_slices_and_self_description(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    group = open_group(path, SHARD)
    dims = group_dims(group, SHARD)
    assert dims["S"] == 3
    assert dims["N"] == arrays["points/offsets"][-1] == len(arrays["points/xyz"])
    assert dims["M"] == len(arrays["features/pooled"])
    assert dims["E"] == attrs["feature_dim"] == 8
    offsets = group["points/offsets"][:]
    rows = sample_slice(offsets, 1)
    np.testing.assert_array_equal(group["points/xyz"][rows], arrays["points/xyz"][offsets[1] : offsets[2]])
    xyz = group["points/xyz"]
    assert xyz.metadata.dimension_names == ("N", None)
    assert xyz.attrs["unit"] == "m"
    assert group["calib/cam_from_lidar"].shape == (3, 6, 4, 4)
    with pytest.raises(IndexError):
        sample_slice(offsets, 3)


def test_each_array_is_one_zarr_shard_file(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    data_files = [p for p in path.rglob("*") if p.is_file() and p.name != "zarr.json"]
    assert len(data_files) == len(arrays)
    codecs = zarr.open_array(path / "points" / "xyz", mode="r").metadata.codecs
    assert type(codecs[0]).__name__ == "ShardingCodec"


def test_empty_samples_are_allowed(tmp_path: Path, rng: np.random.Generator) -> None:
    """A sample with no pairs and no superpixels (so all its superpoints are -1) is valid."""
    arrays, attrs = random_group_data(SHARD, rng, samples=2)
    n1 = int(np.diff(arrays["points/offsets"])[1])
    m0 = int(arrays["superpixels/offsets"][1])
    for name in ("camera", "class_id", "pixel_count", "point_count"):
        arrays[f"superpixels/{name}"] = arrays[f"superpixels/{name}"][:m0]
    arrays["features/pooled"] = arrays["features/pooled"][:m0]
    for key in ("superpixels/offsets", "features/offsets"):
        arrays[key] = np.array([0, m0, m0], dtype=np.int64)
    p0 = arrays["points/offsets"][1]
    arrays["points/superpoint"][p0:] = -1
    d0 = arrays["dense/offsets"][1]
    arrays["dense/superpoint"][d0:] = -1
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    group = open_group(path, SHARD)
    assert group["superpixels/offsets"][:].tolist() == [0, m0, m0]
    assert (group["points/superpoint"][p0:] == -1).all() and n1 > 0


def test_fixed_size_list_accepts_a_stack_of_matrices(tmp_path: Path, rng: np.random.Generator) -> None:
    from superflow.schemas import FRAMES

    data = random_table_data(FRAMES, rng, rows=2)
    mats = np.stack([np.eye(4), np.arange(16.0).reshape(4, 4)])
    data["global_from_lidar"] = mats
    write_table(tmp_path / "frames.parquet", FRAMES, data)
    table = read_table(tmp_path / "frames.parquet", FRAMES, columns=["global_from_lidar"])
    assert table.column_names == ["global_from_lidar"]
    back = np.asarray(table["global_from_lidar"].to_pylist()).reshape(2, 4, 4)
    np.testing.assert_array_equal(back, mats)
    assert table.schema.field("global_from_lidar").type == pa.list_(pa.float64(), 16)
