"""The SemanticSTF adapter on the synthetic root: the contract, split folders as scenes, the first four of
five floats, whole-value labels through the 19-class map, no poses, the stamps."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES
from superflow.pipeline.datasets.semanticstf.adapter import SemanticStfAdapter
from superflow.schemas.errors import ConfigError
from superflow.synth.semanticstf import SyntheticStf
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file, record_files


def _open(root: Path, **options: object) -> SemanticStfAdapter:
    return open_adapter(adapter_entry("semanticstf"), str(root), "", **options)


def test_the_adapter_meets_the_contract(synthetic_stf: SyntheticStf) -> None:
    adapter = _open(synthetic_stf.root)
    check_adapter(adapter)
    assert adapter.name == "semanticstf" and not adapter.has_poses and not adapter.has_cameras
    assert adapter.class_names == CLASS_NAMES  # SemanticKITTI's 19 classes, compact ids
    assert [(s.name, s.sample_tokens) for s in adapter.scenes()] == [
        ("test", ("test_000000",)), ("train", ("train_000000", "train_000001")),
        ("val", ("val_000000", "val_000001"))]
    assert _open(synthetic_stf.root.parent).root == synthetic_stf.root  # the folder holding SemanticSTF/ too


def test_points_drop_the_fifth_float_and_labels_are_whole_values(synthetic_stf: SyntheticStf) -> None:
    adapter = _open(synthetic_stf.root)
    record = adapter.record("val_000001")
    points = np.fromfile(record.lidar_path, dtype="<f4").reshape(-1, 5)
    labels = np.fromfile(record.lidarseg_path, dtype="<i4")
    scan = adapter.scan(record)
    np.testing.assert_array_equal(scan.xyz, points[:, :3])
    np.testing.assert_array_equal(scan.intensity, points[:, 3])  # 0..255 as stored
    assert not scan.ring.any()
    np.testing.assert_array_equal(scan.label, np.where(labels == 20, 0, labels))  # 1..19 -> class k, 0/20 ignore
    assert 20 in set(np.unique(labels).tolist()) and scan.label.max() <= 19


def test_no_poses_and_times_only_for_order(synthetic_stf: SyntheticStf) -> None:
    adapter = _open(synthetic_stf.root)
    first, second = adapter.record("train_000000"), adapter.record("train_000001")
    np.testing.assert_array_equal(second.global_from_lidar, np.eye(4))
    assert (first.timestamp_us, second.timestamp_us) == (0, 100_000)
    assert (first.next_sample_token, second.prev_sample_token, second.next_sample_token) == (
        "train_000001", "train_000000", "")


@pytest.mark.parametrize("options, scenes", [({"split": "val"}, ["val"]), ({"split": "train"}, ["train"]),
                                             ({"scenes": ("test", "val")}, ["test", "val"])])
def test_split_folders_are_the_split(synthetic_stf: SyntheticStf, options: dict, scenes: list[str]) -> None:
    assert [s.name for s in _open(synthetic_stf.root, **options).scenes()] == scenes


def test_unknown_or_absent_split(synthetic_stf: SyntheticStf, stf_copy: Path) -> None:
    with pytest.raises(ConfigError, match=r"dataset.split=\['valid'\]: SemanticSTF's scenes are its split folders"):
        _open(synthetic_stf.root, split="valid")
    with pytest.raises(ConfigError, match=r"names split folders outside dataset.split=.train."):
        _open(synthetic_stf.root, split="train", scenes=("val",))
    shutil.rmtree(stf_copy / "test")
    with pytest.raises(ConfigError, match=r"holds no test/velodyne/ \(present: \['train', 'val'\]\)"):
        SemanticStfAdapter(stf_copy, split="test")


def test_names_need_not_be_numbers_and_labels_may_be_absent(stf_copy: Path) -> None:
    for suffix, sub in ((".bin", "velodyne"), (".label", "labels")):
        (stf_copy / "train" / sub / f"000001{suffix}").rename(stf_copy / "train" / sub / f"2018-02-12_07-13-34{suffix}")
    shutil.rmtree(stf_copy / "test" / "labels")
    adapter = SemanticStfAdapter(stf_copy)
    assert adapter.scenes()[1].sample_tokens == ("train_000000", "train_2018-02-12_07-13-34")
    assert adapter.record("test_000000").lidarseg_path is None
    assert not adapter.scan(adapter.record("test_000000")).label.any()
    check_adapter(adapter)


def test_stamps_follow_the_frame_files(synthetic_stf: SyntheticStf, tmp_path: Path) -> None:
    root = tmp_path / "SemanticSTF"
    shutil.copytree(synthetic_stf.root, root)
    adapter = SemanticStfAdapter(root)
    record = adapter.record("val_000000")
    assert record_files(record) == (root / "val" / "velodyne" / "000000.bin", root / "val" / "labels" / "000000.label")
    for path in record_files(record):
        check_stamp_follows_file(adapter, "val_000000", path)
    before = adapter.input_stamp("val_000001")
    (root / "val" / "labels" / "000000.label").unlink()
    assert adapter.input_stamp("val_000001") == before
    assert adapter.input_stamp("val_000000")["files"][1][1:] == (None, None)  # listed although absent
