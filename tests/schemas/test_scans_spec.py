"""The superflow.scans spec: a strict subset of the training shard, write -> read, version checks."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from superflow.schemas import SHARD, SchemaError, SchemaVersionError, open_group, spec_by_id, write_group
from superflow.schemas.scans import POSES_DATASET, POSES_NONE, SCANS, scans_relpath
from superflow.synth.random_shards import random_group_data


def test_scans_is_a_strict_subset_of_the_shard_layout() -> None:
    shard = dict(SHARD.arrays())
    for path, arr in SCANS.arrays():
        assert path in shard, path
        other = shard[path]
        assert (arr.dtype, arr.shape, arr.offsets) == (other.dtype, other.shape, other.offsets), path
        # Same unit; only the clock's origin may differ (SemanticKITTI times start at its sequence).
        assert arr.unit.split(" ")[0] == other.unit.split(" ")[0], path
    assert len(list(SCANS.arrays())) < len(shard)
    # Attributes: the shard's, less the camera and teacher ones, plus `poses` (training shards are written
    # for camera datasets, whose poses are always the dataset's; a scans folder may come from one without).
    assert {a.name for a in SCANS.attrs} - {"poses"} < {a.name for a in SHARD.attrs}
    assert spec_by_id("superflow.scans") is SCANS
    assert scans_relpath(3) == "scans/scan-00003.zarr"
    assert SCANS.produced_by == "write" and "superflow-pipeline run --stage write" in SCANS.rerun_hint()


@pytest.mark.parametrize("num_classes", [3, 19])
def test_write_then_read(tmp_path: Path, rng: np.random.Generator, num_classes: int) -> None:
    names = [f"class-{i}" for i in range(num_classes)]
    arrays, attrs = random_group_data(SCANS, rng, samples=4, attrs={"class_names": names, "dataset": "semantickitti"})
    arrays["points/label"] = rng.integers(0, num_classes + 1, len(arrays["points/xyz"])).astype(np.uint8)
    path = tmp_path / scans_relpath(0)
    write_group(path, SCANS, arrays, attrs)
    group = open_group(path, SCANS)
    for key, values in arrays.items():
        assert group[key].dtype == values.dtype, key
        np.testing.assert_array_equal(group[key][...], values, err_msg=key)
    stored = group.attrs.asdict()
    assert (stored["schema_id"], stored["schema_version"]) == ("superflow.scans", SCANS.version)
    assert stored["class_names"] == names and stored["sample_tokens"] == attrs["sample_tokens"]


def test_version_and_id_mismatch(tmp_path: Path, rng: np.random.Generator) -> None:
    arrays, attrs = random_group_data(SCANS, rng, samples=2)
    path = write_group(tmp_path / "g.zarr", SCANS, arrays, attrs)
    expected = f"found schema superflow.scans v{SCANS.version}, this code expects superflow.shard v{SHARD.version}"
    with pytest.raises(SchemaVersionError, match=expected):
        open_group(path, SHARD)
    meta_path = path / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"]["schema_version"] = SCANS.version + 1
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(SchemaVersionError, match=rf"found schema superflow.scans v{SCANS.version + 1}.*superflow-pipeline run --stage write"):
        open_group(path, SCANS)


def test_poses_attr_is_declared_and_checked(tmp_path: Path, rng: np.random.Generator) -> None:
    arrays, attrs = random_group_data(SCANS, rng, samples=2)
    assert attrs["poses"] == POSES_DATASET  # the first of the declared choices
    for value in (POSES_DATASET, POSES_NONE):
        path = write_group(tmp_path / f"{value}.zarr", SCANS, arrays, {**attrs, "poses": value})
        assert open_group(path, SCANS).attrs["poses"] == value
    with pytest.raises(SchemaError, match=r"attribute 'poses' is 'identity', superflow.scans allows \['dataset', 'none'\]"):
        write_group(tmp_path / "bad.zarr", SCANS, arrays, {**attrs, "poses": "identity"})
    without = {k: v for k, v in attrs.items() if k != "poses"}
    with pytest.raises(SchemaError, match="missing attribute 'poses'"):
        write_group(tmp_path / "none.zarr", SCANS, arrays, without)


def test_a_version_2_group_gets_the_rerun_advice(tmp_path: Path, rng: np.random.Generator) -> None:
    # What the write stage wrote before `poses` existed: version 2, no `poses` attribute.
    arrays, attrs = random_group_data(SCANS, rng, samples=2)
    path = write_group(tmp_path / "g.zarr", SCANS, arrays, attrs)
    meta_path = path / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"]["schema_version"] = 2
    del meta["attributes"]["poses"]
    meta_path.write_text(json.dumps(meta))
    assert SCANS.version == 3
    with pytest.raises(SchemaVersionError, match=r"found schema superflow.scans v2, this code expects superflow.scans "
                                                 r"v3; re-run the 'write' stage: superflow-pipeline run --stage write --force"):
        open_group(path, SCANS)


def test_write_refuses_a_shard_only_array(tmp_path: Path, rng: np.random.Generator) -> None:
    arrays, attrs = random_group_data(SCANS, rng, samples=2)
    arrays["points/superpoint"] = np.zeros(len(arrays["points/xyz"]), dtype=np.int32)
    with pytest.raises(SchemaError, match=r"undeclared array\(s\) \['points/superpoint'\]"):
        write_group(tmp_path / "g.zarr", SCANS, arrays, attrs)
