"""write_group and open_group refuse data that breaks the SHARD declaration, naming the array."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr

from superflow.schemas import SHARD, SchemaError, SchemaVersionError, open_group, write_group
from superflow.synth.random_shards import random_group_data


def _refused(tmp_path: Path, arrays: dict[str, np.ndarray], attrs: dict[str, Any], pattern: str) -> None:
    path = tmp_path / "shard.zarr"
    with pytest.raises(SchemaError, match=pattern) as err:
        write_group(path, SHARD, arrays, attrs)
    assert not isinstance(err.value, SchemaVersionError)
    assert not path.exists()


def test_wrong_dtype(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    arrays["points/xyz"] = arrays["points/xyz"].astype(np.float64)
    _refused(tmp_path, arrays, attrs, r"points/xyz has dtype float64, declared float32")


def test_wrong_rank(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    arrays["points/intensity"] = arrays["points/intensity"][:, None]
    _refused(tmp_path, arrays, attrs, r"points/intensity has rank 2 .* declared rank 1 \(N,\)")


def test_inconsistent_symbolic_dim(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    n = len(arrays["points/label"])
    arrays["points/label"] = arrays["points/label"][:-1]
    _refused(tmp_path, arrays, attrs, rf"points/label axis 0 gives N={n - 1}, but points/xyz gives N={n}")


def test_wrong_literal_dim_and_disagreeing_cameras(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    _refused(tmp_path, {**arrays, "calib/cam_from_lidar": arrays["calib/cam_from_lidar"][:, :, :3]}, attrs,
             r"calib/cam_from_lidar axis 2 has size 3, declared 4")
    arrays["calib/intrinsics"] = arrays["calib/intrinsics"][:, :5]
    _refused(tmp_path, arrays, attrs, r"calib/intrinsics axis 1 gives C=5, but calib/cam_from_lidar gives C=6")


def test_cameras_and_classes_are_the_data_s_own(tmp_path: Path) -> None:
    """A Waymo-shaped shard (5 cameras, 22 classes) is valid; indices past its own C or K are not."""
    names = [f"class-{i}" for i in range(22)]
    cameras = ["FRONT", "FRONT_LEFT", "FRONT_RIGHT", "SIDE_LEFT", "SIDE_RIGHT"]
    arrays, attrs = random_group_data(SHARD, np.random.default_rng(3), samples=3,
                                      attrs={"camera_channels": cameras, "class_names": names})
    assert arrays["calib/intrinsics"].shape[1] == 5 and int(arrays["pairs/camera"].max()) <= 4
    arrays["points/label"][:2] = (22, 0)
    write_group(tmp_path / "ok.zarr", SHARD, arrays, attrs)
    group = open_group(tmp_path / "ok.zarr", SHARD)
    assert list(group.attrs["camera_channels"]) == cameras and len(group.attrs["class_names"]) == 22
    camera = arrays["pairs/camera"].copy()
    camera[0] = 5
    _refused(tmp_path, {**arrays, "pairs/camera": camera}, attrs, r"pairs/camera holds 5, but C = 5 bounds it")
    label = arrays["points/label"].copy()
    label[0] = 23
    _refused(tmp_path, {**arrays, "points/label": label}, attrs, r"points/label holds 23, but K\+1 = 23 bounds it")


def test_offsets_not_ending_at_the_array_length(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    arrays["points/offsets"] = arrays["points/offsets"].copy()
    arrays["points/offsets"][-1] -= 1
    _refused(
        tmp_path, arrays, attrs,
        r"offsets array points/offsets ends at \d+ but array points/xyz has \d+ rows",
    )


def test_offsets_decreasing_or_not_starting_at_zero(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    good = arrays["dense/offsets"].copy()
    arrays["dense/offsets"] = np.array([0, good[2], good[1], good[3]], dtype=np.int64)
    _refused(tmp_path, arrays, attrs, r"offsets array dense/offsets decreases at sample 1")
    arrays["dense/offsets"] = good + 1
    _refused(tmp_path, arrays, attrs, r"offsets array dense/offsets must start at 0")


def test_feature_offsets_must_copy_superpixel_offsets(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    offsets = arrays["superpixels/offsets"].copy()
    offsets[1] += 1 if offsets[2] > offsets[1] + 1 else -1
    arrays["features/offsets"] = offsets
    _refused(tmp_path, arrays, attrs, r"offsets array features/offsets must equal superpixels/offsets")


def test_missing_and_undeclared_arrays(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    _refused(
        tmp_path, {k: v for k, v in arrays.items() if k != "pairs/uv"}, attrs,
        r"missing array\(s\) \['pairs/uv'\]",
    )
    extra = {**arrays, "points/rgb": np.zeros((3,), np.uint8)}
    _refused(tmp_path, extra, attrs, r"undeclared array\(s\) \['points/rgb'\]")


def test_values_out_of_range_and_bad_local_indices(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    label = arrays["points/label"].copy()
    label[0] = 17
    _refused(
        tmp_path, {**arrays, "points/label": label}, attrs,
        r"points/label holds 17, but K\+1 = 17 bounds it \(K from the group's arrays and attributes\)",
    )
    # A point index equal to the sample's own point count is one past its last point.
    point_index = arrays["pairs/point_index"].copy()
    first_pair_of_sample_1 = arrays["pairs/offsets"][1]
    points_in_sample_1 = int(np.diff(arrays["points/offsets"])[1])
    point_index[first_pair_of_sample_1] = points_in_sample_1
    _refused(
        tmp_path, {**arrays, "pairs/point_index": point_index}, attrs,
        r"pairs/point_index\[\d+\] = \d+ in sample 1",
    )
    superpoint = arrays["dense/superpoint"].copy()
    superpoint[-1] = -2
    _refused(
        tmp_path, {**arrays, "dense/superpoint": superpoint}, attrs,
        r"dense/superpoint holds values in \[-2",
    )


def test_attribute_checks(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    _refused(
        tmp_path, arrays, {k: v for k, v in attrs.items() if k != "teacher"},
        r"missing attribute 'teacher'",
    )
    _refused(
        tmp_path, arrays, {**attrs, "sample_tokens": ["a", "b"]},
        r"'sample_tokens' gives 2 for S, the arrays give 3",
    )
    _refused(
        tmp_path, arrays, {**attrs, "feature_dim": 16},
        r"'feature_dim' gives 16 for E, the arrays give 8",
    )
    _refused(tmp_path, arrays, {**attrs, "num_sweeps": "ten"}, r"'num_sweeps' must be int")
    _refused(
        tmp_path, arrays, {**attrs, "camera_channels": ["CAM_FRONT"]},
        r"'camera_channels' gives 1 for C, the arrays give 6",
    )
    _refused(tmp_path, arrays, {**attrs, "schema_version": 9}, r"set by write_group")


def test_non_numpy_input_is_refused(tmp_path: Path, shard_data) -> None:
    arrays, attrs = shard_data
    arrays["calib/timestamp_us"] = arrays["calib/timestamp_us"].tolist()
    _refused(tmp_path, arrays, attrs, r"calib/timestamp_us must be a numpy array")


def _written(tmp_path: Path, shard_data) -> tuple[Path, zarr.Group]:
    arrays, attrs = shard_data
    path = tmp_path / "shard.zarr"
    write_group(path, SHARD, arrays, attrs)
    return path, zarr.open_group(path, mode="r+")


def test_open_refuses_a_corrupted_offsets_array(tmp_path: Path, shard_data) -> None:
    path, group = _written(tmp_path, shard_data)
    offsets = group["pairs/offsets"][:]
    offsets[-1] += 5
    group["pairs/offsets"][:] = offsets
    pattern = r"offsets array pairs/offsets ends at \d+ but array pairs/point_index"
    with pytest.raises(SchemaError, match=pattern):
        open_group(path, SHARD)


def test_open_refuses_wrong_dtype_missing_and_extra_members(tmp_path: Path, shard_data) -> None:
    path, group = _written(tmp_path, shard_data)
    ring = group["points/ring"][...]
    n = ring.shape[0]
    del group["points/ring"]
    with pytest.raises(SchemaError, match=r"missing array\(s\) \['points/ring'\]"):
        open_group(path, SHARD)
    group["points"].create_array("ring", shape=(n,), dtype="int32")
    with pytest.raises(SchemaError, match=r"points/ring has dtype int32, declared uint8"):
        open_group(path, SHARD)
    del group["points/ring"]
    group["points"].create_array("ring", shape=(n,), dtype="uint8")[...] = ring
    open_group(path, SHARD)  # repaired
    group.create_group("scratch")
    with pytest.raises(SchemaError, match=r"undeclared sub-group\(s\) \['scratch'\]"):
        open_group(path, SHARD)


def test_open_refuses_a_broken_attribute_and_bad_mode(tmp_path: Path, shard_data) -> None:
    path, group = _written(tmp_path, shard_data)
    group.attrs["sample_tokens"] = ["only-one"]
    with pytest.raises(SchemaError, match=r"'sample_tokens' gives 1 for S"):
        open_group(path, SHARD)
    with pytest.raises(ValueError, match="mode"):
        open_group(path, SHARD, mode="w")


def test_open_refuses_a_directory_that_is_not_a_zarr_group(tmp_path: Path) -> None:
    (tmp_path / "shard.zarr").mkdir()
    with pytest.raises(SchemaError, match="not a Zarr v3 group"):
        open_group(tmp_path / "shard.zarr", SHARD)
