"""Spec declarations are checked when they are built; constants match the nuScenes conventions."""

from __future__ import annotations

import dataclasses

import pytest

from superflow.schemas import (
    ALL_SPECS,
    CAMERA_CHANNELS,
    CLASS_NAMES,
    FRAMES,
    SHARD,
    ArraySpec,
    ConfigError,
    DimSpec,
    GroupSpec,
    SchemaError,
    SubgroupSpec,
    class_id,
    shard_relpath,
    spec_by_id,
)
from superflow.schemas.catalog import check_catalog
from superflow.schemas.spec import AttrSpec, parse_dim


def _group(*arrays: ArraySpec, dims: tuple[str, ...] = ("S", "N")) -> GroupSpec:
    return GroupSpec(
        id="test.group", version=1, produced_by="test", path="g.zarr", description="",
        dims=tuple(DimSpec(d, "") for d in dims), subgroups=(SubgroupSpec("g", "", arrays),),
    )


def test_parse_dim() -> None:
    assert parse_dim(6) == (None, 6)
    assert parse_dim("N") == ("N", 0)
    assert parse_dim("S+1") == ("S", 1)
    with pytest.raises(SchemaError, match="neither an int"):
        parse_dim("S-1")


def test_declaration_errors_are_caught_when_the_spec_is_built() -> None:
    offsets = ArraySpec("offsets", "int64", ("S+1",), "")
    with pytest.raises(SchemaError, match="undeclared dim 'Q'"):
        _group(ArraySpec("x", "float32", ("Q",), ""))
    with pytest.raises(SchemaError, match="refers to unknown array 'g/nope'"):
        _group(ArraySpec("x", "float32", ("N",), "", offsets="g/nope"))
    with pytest.raises(SchemaError, match="offsets array g/offsets must be int64"):
        _group(
            ArraySpec("x", "float32", ("N",), "", offsets="g/offsets"),
            ArraySpec("offsets", "int32", ("S+1",), ""),
        )
    with pytest.raises(SchemaError, match="duplicate array paths"):
        _group(offsets, offsets)
    with pytest.raises(SchemaError, match="kind 'float'"):
        AttrSpec("a", "float", "")
    with pytest.raises(SchemaError, match="unknown dtype 'floatt32'"):
        ArraySpec("x", "floatt32", ("N",), "")
    ok = _group(ArraySpec("x", "float32", ("N",), "", offsets="g/offsets"), offsets)
    assert ok.offsets_paths() == ("g/offsets",)


def test_specs_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        FRAMES.version = 2  # type: ignore[misc]


def test_catalog() -> None:
    assert {s.id for s in ALL_SPECS} == {"superflow.frames", "superflow.shard", "superflow.manifest", "superflow.scans"}
    assert spec_by_id("superflow.shard") is SHARD
    with pytest.raises(SchemaError, match="known: "):
        spec_by_id("superflow.nope")
    with pytest.raises(SchemaError, match=r"duplicate id\(s\) \['superflow.frames'\]"):
        check_catalog((FRAMES, dataclasses.replace(FRAMES, path="other.parquet")))


def test_every_ragged_array_has_offsets_and_every_offsets_is_s_plus_one() -> None:
    for path, arr in SHARD.arrays():
        first = parse_dim(arr.shape[0])[0]
        if path.startswith("calib/"):
            assert first == "S" and not arr.offsets, path
        elif arr.name != "offsets":
            assert arr.offsets == path.split("/")[0] + "/offsets", path
        else:
            assert arr.shape == ("S+1",) and arr.dtype == "int64", path


def test_constants() -> None:
    assert len(CLASS_NAMES) == 16 and CLASS_NAMES[0] == "barrier" and CLASS_NAMES[-1] == "vegetation"
    assert class_id("barrier") == 1 and class_id("vegetation") == 16 and class_id("car") == 4
    with pytest.raises(ConfigError, match="known"):
        class_id("unicorn")
    assert CAMERA_CHANNELS == (
        "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT",
    )
    assert shard_relpath(12) == "shards/shard-00012.zarr"
