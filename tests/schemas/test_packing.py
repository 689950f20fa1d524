"""`pack_group` / `split_group`: known answers on a tiny hand-made spec, and the real specs round-tripped."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from superflow.schemas import SCANS, SHARD, SchemaError, open_group, verify_group, write_group
from superflow.schemas.packing import pack_group, split_group
from superflow.schemas.spec import ArraySpec, AttrSpec, DimSpec, GroupSpec, SubgroupSpec
from superflow.synth.random_shards import random_group_data


def _offsets(equal_to: str = "") -> ArraySpec:
    return ArraySpec("offsets", "int64", ("S+1",), "offsets", equal_to=equal_to)


TINY = GroupSpec(
    id="test.tiny", version=1, produced_by="write", path="tiny.zarr", description="a tiny group",
    dims=(DimSpec("S", "samples"), DimSpec("N", "points"), DimSpec("M", "segments"), DimSpec("E", "width")),
    subgroups=(
        SubgroupSpec("pts", "points", (
            ArraySpec("xyz", "float32", ("N", 3), "xyz", offsets="pts/offsets"),
            ArraySpec("seg", "int32", ("N",), "segment", offsets="pts/offsets", indexes="seg/offsets",
                      value_range=(-1, 100)),
            _offsets(),
        )),
        SubgroupSpec("seg", "segments", (ArraySpec("size", "int32", ("M",), "size", offsets="seg/offsets"), _offsets())),
        SubgroupSpec("feat", "features", (
            ArraySpec("pooled", "float16", ("M", "E"), "feature", offsets="feat/offsets"),
            _offsets(equal_to="seg/offsets"),
        )),
        SubgroupSpec("calib", "per sample", (
            ArraySpec("pose", "float64", ("S", 4, 4), "pose"),
            ArraySpec("time", "int64", ("S",), "time"),
        )),
    ),
    attrs=(AttrSpec("sample_tokens", "str_list", "tokens", dim="S"),),
)


def _sample(points: int, segments: int, *, seed: int = 0, width: int = 2) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    return {
        "pts/xyz": rng.standard_normal((points, 3)),
        "pts/seg": rng.integers(-1, max(segments, 1), points) if segments else np.full(points, -1),
        "seg/size": np.arange(segments) + 10,
        "feat/pooled": rng.standard_normal((segments, width)),
        "calib/pose": np.eye(4) * (seed + 1),
        "calib/time": 1000 + seed,
    }


def test_offsets_rows_and_per_sample_entries_are_packed_in_sample_order() -> None:
    samples = [_sample(2, 1, seed=0), _sample(0, 2, seed=1), _sample(3, 0, seed=2)]
    out = pack_group(TINY, samples)
    assert list(out) == [p for p, _ in TINY.arrays()]
    np.testing.assert_array_equal(out["pts/offsets"], [0, 2, 2, 5])
    np.testing.assert_array_equal(out["seg/offsets"], [0, 1, 3, 3])
    assert out["pts/offsets"].dtype == np.int64
    np.testing.assert_array_equal(out["pts/xyz"][2:5], samples[2]["pts/xyz"].astype(np.float32))
    np.testing.assert_array_equal(out["seg/size"], [10, 10, 11])
    np.testing.assert_array_equal(out["calib/time"], [1000, 1001, 1002])
    assert out["calib/pose"].shape == (3, 4, 4) and out["calib/pose"][1, 0, 0] == 2.0


def test_equal_to_offsets_are_a_copy() -> None:
    out = pack_group(TINY, [_sample(1, 2), _sample(1, 3)])
    np.testing.assert_array_equal(out["feat/offsets"], [0, 2, 5])
    np.testing.assert_array_equal(out["feat/offsets"], out["seg/offsets"])
    assert not np.shares_memory(out["feat/offsets"], out["seg/offsets"])


def test_equal_to_mismatch_names_both_arrays_and_the_sample() -> None:
    bad = _sample(1, 3)
    bad["feat/pooled"] = bad["feat/pooled"][:2]
    with pytest.raises(SchemaError, match=r"sample 1 gives 3 rows of seg/size but 2 rows of feat/pooled.*equal_to"):
        pack_group(TINY, [_sample(1, 2), bad])


def test_arrays_sharing_offsets_must_agree_per_sample() -> None:
    bad = _sample(4, 1)
    bad["pts/seg"] = bad["pts/seg"][:3]
    with pytest.raises(SchemaError, match=r"sample 0 gives 4 rows of pts/xyz but 3 rows of pts/seg"):
        pack_group(TINY, [bad])


def test_values_are_cast_to_the_declared_dtype() -> None:
    sample = _sample(2, 1)
    sample["pts/xyz"] = [[0.5, 1.0, 2.0], [3.0, 4.0, 5.25]]  # nested lists of Python floats
    sample["calib/pose"] = np.eye(4, dtype=np.float32).tolist()
    out = pack_group(TINY, [sample])
    dtypes = {p: out[p].dtype for p in out}
    assert dtypes == {p: np.dtype(a.dtype) for p, a in TINY.arrays()}
    np.testing.assert_array_equal(out["pts/xyz"], np.array([[0.5, 1, 2], [3, 4, 5.25]], np.float32))


def test_flat_values_are_reshaped_to_the_literal_trailing_dims() -> None:
    sample = _sample(2, 1)
    sample["pts/xyz"] = np.arange(6.0)  # two points, flat
    sample["calib/pose"] = np.arange(16.0)  # one row-major 4x4
    sample["calib/time"] = np.array([7])  # a (1,) entry for a per-sample scalar
    out = pack_group(TINY, [sample])
    np.testing.assert_array_equal(out["pts/xyz"], [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(out["calib/pose"][0], np.arange(16.0).reshape(4, 4))
    np.testing.assert_array_equal(out["pts/offsets"], [0, 2])
    assert out["calib/time"].tolist() == [7]


def test_a_value_that_does_not_fit_the_trailing_dims_names_key_and_sample() -> None:
    bad = _sample(2, 1)
    bad["pts/xyz"] = np.arange(5.0)
    with pytest.raises(SchemaError, match=r"pts/xyz.*sample 1 gives shape \(5,\)"):
        pack_group(TINY, [_sample(1, 1), bad])
    bad["pts/xyz"] = np.zeros((6, 2))  # full rank but the wrong width: never reinterpreted as (4, 3)
    with pytest.raises(SchemaError, match=r"pts/xyz.*sample 0 gives shape \(6, 2\), which does not fit \(rows, 3\)"):
        pack_group(TINY, [bad])


def test_symbolic_trailing_dim_comes_from_the_data_and_must_agree() -> None:
    out = pack_group(TINY, [_sample(1, 2, width=5), _sample(1, 1, width=5)])
    assert out["feat/pooled"].shape == (3, 5)
    with pytest.raises(SchemaError, match=r"feat/pooled: sample 1 gives E=4, but E=5"):
        pack_group(TINY, [_sample(1, 2, width=5), _sample(1, 1, width=4)])
    with pytest.raises(SchemaError, match=r"feat/pooled: sample 0 gives E=5, but E=3"):
        pack_group(TINY, [_sample(1, 2, width=5)], dims={"E": 3})


def test_a_flat_value_needs_dims_for_a_symbolic_trailing_dim() -> None:
    sample = _sample(1, 2, width=3)
    sample["feat/pooled"] = sample["feat/pooled"].ravel()
    with pytest.raises(SchemaError, match=r"cannot tell dim 'E' \(sample 0 gives shape \(6,\)\).*dims=\{'E'"):
        pack_group(TINY, [sample])
    out = pack_group(TINY, [sample], dims={"E": 3})
    assert out["feat/pooled"].shape == (2, 3)


def test_zero_samples_give_empty_arrays_of_the_declared_shape() -> None:
    out = pack_group(TINY, [], dims={"E": 4})
    shapes = {p: a.shape for p, a in out.items()}
    assert shapes == {
        "pts/xyz": (0, 3), "pts/seg": (0,), "pts/offsets": (1,), "seg/size": (0,), "seg/offsets": (1,),
        "feat/pooled": (0, 4), "feat/offsets": (1,), "calib/pose": (0, 4, 4), "calib/time": (0,),
    }
    assert out["pts/offsets"].tolist() == [0] and out["feat/pooled"].dtype == np.float16
    with pytest.raises(SchemaError, match=r"feat/pooled.*no samples.*dims="):
        pack_group(TINY, [])


def test_samples_with_zero_rows_give_empty_rows_and_zero_offsets() -> None:
    out = pack_group(TINY, [_sample(0, 0, width=6), _sample(0, 0, width=6)])
    assert out["pts/xyz"].shape == (0, 3) and out["feat/pooled"].shape == (0, 6)
    assert out["pts/offsets"].tolist() == [0, 0, 0] and out["feat/offsets"].tolist() == [0, 0, 0]
    assert out["calib/pose"].shape == (2, 4, 4)


def test_unknown_missing_and_offsets_keys_are_refused_with_the_sample_index() -> None:
    extra = {**_sample(1, 1), "pts/colour": np.zeros((1, 3))}
    with pytest.raises(SchemaError, match=r"sample 1 gives unknown key 'pts/colour'"):
        pack_group(TINY, [_sample(1, 1), extra])
    missing = _sample(1, 1)
    del missing["calib/time"]
    with pytest.raises(SchemaError, match=r"sample 0 lacks array\(s\) \['calib/time'\]"):
        pack_group(TINY, [missing])
    given = {**_sample(1, 1), "pts/offsets": np.array([0, 1])}
    with pytest.raises(SchemaError, match=r"sample 0 gives 'pts/offsets', an offsets array"):
        pack_group(TINY, [given])
    with pytest.raises(SchemaError, match=r"dims \['F'\] are not declared"):
        pack_group(TINY, [_sample(1, 1)], dims={"F": 2})


def test_pack_write_read_round_trip(tmp_path: Path) -> None:
    samples = [_sample(3, 2, seed=0), _sample(0, 1, seed=1), _sample(4, 3, seed=2)]
    packed = pack_group(TINY, samples)
    path = write_group(tmp_path / "tiny.zarr", TINY, packed, {"sample_tokens": ["a", "b", "c"]})
    read = verify_group(open_group(path, TINY), TINY, str(path))
    for key, arr in packed.items():
        assert read[key].dtype == arr.dtype
        np.testing.assert_array_equal(read[key], arr)
    for got, want in zip(split_group(TINY, read), samples, strict=True):
        assert set(got) == set(want)
        for key, value in want.items():
            np.testing.assert_array_equal(got[key], np.asarray(value, dtype=TINY.array(key).dtype))


@pytest.mark.parametrize("spec", [SHARD, SCANS], ids=lambda s: s.id)
def test_packing_the_samples_of_a_real_group_gives_it_back(spec: GroupSpec) -> None:
    arrays, _ = random_group_data(spec, np.random.default_rng(7), samples=4)
    packed = pack_group(spec, split_group(spec, arrays))
    assert list(packed) == list(dict(spec.arrays()))
    for key, arr in arrays.items():
        assert packed[key].dtype == arr.dtype and packed[key].shape == arr.shape, key
        np.testing.assert_array_equal(packed[key], arr)


def test_a_spec_without_offsets_has_no_sample_dim() -> None:
    flat = GroupSpec(
        id="test.flat", version=1, produced_by="write", path="flat.zarr", description="no offsets",
        dims=(DimSpec("S", "rows"),),
        subgroups=(SubgroupSpec("a", "a", (ArraySpec("v", "int32", ("S",), "v"),)),),
    )
    with pytest.raises(SchemaError, match="cannot tell the sample dim"):
        pack_group(flat, [{"a/v": 1}])
