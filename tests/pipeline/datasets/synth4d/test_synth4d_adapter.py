"""The Synth4D adapter on the synthetic release: contract, unpadded and padded names in number order,
the split pickles (and a malicious one refused), labels through the map, the sensor set, the engine and
the bad inputs."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.datasets.synth4d.adapter import Synth4dAdapter
from superflow.synth.rellis3d import SyntheticRellis3d
from superflow.synth.synth4d import SyntheticSynth4d, write_synthetic_synth4d
from superflow.schemas.errors import ConfigError
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file, record_files
from tests.pipeline.datasets.scan_folder_checks import (
    check_engine_run,
    check_truncated_scan_is_quarantined,
    check_wrong_layout,
    mapped,
    open_dataset,
    yaml_map,
)
from tests.pipeline.datasets.scan_folder_fixtures import copy_of

TOKEN = "Town03_000010"


def test_contract_and_number_order(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    adapter = open_dataset("synth4d", synth4d.root)
    check_adapter(adapter)
    assert (adapter.name, adapter.has_poses, adapter.num_beams) == ("synth4d/kitti_synth", False, 64)
    names = sorted(p.name for p in (synth4d.root / "kitti_synth" / "Town03" / "velodyne").iterdir())
    assert names == ["0.npy", "1.npy", "10.npy", "11.npy", "2.npy"]  # the trap: a string sort is wrong
    assert adapter.scenes()[0].sample_tokens == ("Town03_000000", "Town03_000001", "Town03_000002", "Town03_000010",
                                                 "Town03_000011")
    assert adapter.record(TOKEN).timestamp_us == 10 * 100_000
    copy = Synth4dAdapter(copy_of(synth4d.root, tmp_path), split="validation")
    for path in (*record_files(copy.record(TOKEN)), copy.split_file):
        check_stamp_follows_file(copy, TOKEN, path)


def test_labels_are_carla_tags_through_the_map(synth4d: SyntheticSynth4d) -> None:
    adapter = Synth4dAdapter(synth4d.root)
    record = adapter.record(TOKEN)
    points, tags = np.load(record.lidar_path), np.load(record.lidarseg_path)
    scan = adapter.scan(record)
    np.testing.assert_array_equal(scan.label, mapped(tags, yaml_map("synth4d", "synth4d")))
    np.testing.assert_array_equal(scan.xyz, points[:, :3])
    np.testing.assert_array_equal(scan.intensity, points[:, 3])
    assert adapter.class_names == ("vehicle", "pedestrian", "road", "sidewalk", "terrain", "manmade", "vegetation")


def test_padded_names_and_wider_float64_arrays_read_too(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    root = copy_of(synth4d.root, tmp_path)
    town = root / "kitti_synth" / "Town03"
    before = Synth4dAdapter(root).scan(Synth4dAdapter(root).record(TOKEN))
    points = np.load(town / "velodyne" / "10.npy")
    np.save(town / "velodyne" / "000010.npy", np.column_stack([points, np.ones(len(points))]).astype(np.float64))
    (town / "velodyne" / "10.npy").unlink()
    (town / "labels" / "10.npy").rename(town / "labels" / "000010.npy")
    adapter = Synth4dAdapter(root, split="validation")  # frame 10 is listed; its file is found padded
    assert adapter.record(TOKEN).lidar_path.name == "000010.npy"
    after = adapter.scan(adapter.record(TOKEN))
    np.testing.assert_allclose(after.xyz, before.xyz)
    np.testing.assert_array_equal(after.label, before.label)
    np.save(town / "velodyne" / "10.npy", points)
    with pytest.raises(MissingTableError, match=r"000010\.npy and .*/10\.npy are both scan 10"):
        Synth4dAdapter(root)


def test_split_pickles(synth4d: SyntheticSynth4d) -> None:
    for split in ("train", "validation"):
        adapter = Synth4dAdapter(synth4d.root, split=split)
        got = {s.name: tuple(int(t.rsplit("_", 1)[1]) for t in s.sample_tokens) for s in adapter.scenes()}
        assert got == synth4d.splits[split]
    with pytest.raises(ConfigError, match=r"unknown Synth4D split 'val'; known: \['train', 'validation'\]"):
        Synth4dAdapter(synth4d.root, split="val")
    with pytest.raises(ConfigError, match=r"names towns \['Town07'\]"):
        Synth4dAdapter(synth4d.root, split="train", scenes=("Town07",))


class _Evil:
    def __reduce__(self) -> tuple:
        return (os.system, ("echo pwned > /dev/null",))


def test_a_split_pickle_that_would_run_code_is_refused(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    root = copy_of(synth4d.root, tmp_path)
    split = root / "splits" / "kitti_synth" / "training_split.pkl"
    split.write_bytes(pickle.dumps({"Town03": _Evil()}))
    with pytest.raises(MissingTableError, match=r"training_split\.pkl is not a pickled dict.*system is not allowed"):
        Synth4dAdapter(root, split="train")
    split.write_bytes(pickle.dumps({"Town03": ["a", "b"]}))
    with pytest.raises(MissingTableError, match=r"entry 'Town03' is not a town name with a list of frame ids"):
        Synth4dAdapter(root, split="train")
    split.unlink()
    with pytest.raises(MissingTableError, match=r"training_split\.pkl cannot be read.*GIPSO's split pickles"):
        Synth4dAdapter(root, split="train")


def test_a_split_frame_not_on_disk_is_one_bad_scan(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    root = copy_of(synth4d.root, tmp_path)
    split = root / "splits" / "kitti_synth" / "validation_split.pkl"
    split.write_bytes(pickle.dumps({"Town03": np.array([1, 4999])}))
    adapter = Synth4dAdapter(root, split="validation")
    with pytest.raises(DataFileError, match=r"Town03/velodyne/4999\.npy cannot be read"):
        adapter.scan(adapter.record("Town03_004999"))
    adapter.scan(adapter.record("Town03_000001"))


def test_the_sensor_set_is_dataset_version(tmp_path: Path) -> None:
    data = write_synthetic_synth4d(tmp_path, sensor_set="nuscenes_synth", towns=("Town07",), frame_ids=(0, 1),
                                   columns=16)
    adapter = open_dataset("synth4d", data.root, version="nuscenes_synth")
    check_adapter(adapter)
    assert (adapter.name, adapter.num_beams) == ("synth4d/nuscenes_synth", 32)
    with pytest.raises(MissingTableError, match=r"no Synth4D folder kitti_synth/<Town>/velodyne/"):
        open_dataset("synth4d", data.root)
    with pytest.raises(ConfigError, match=r"Synth4D has the releases \['kitti_synth', 'nuscenes_synth'\]"):
        open_dataset("synth4d", data.root, version="carla")


def test_engine_run(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    rows = check_engine_run("synth4d", synth4d.root, tmp_path / "out", "dataset.split=validation")
    assert [r["sample_token"] for r in rows] == ["Town03_000001", "Town03_000010", "Town10HD_000001",
                                                 "Town10HD_000010"]


def test_wrong_layout(rellis3d: SyntheticRellis3d) -> None:
    check_wrong_layout("synth4d", rellis3d.root, "kitti_synth/<Town>/velodyne/", "rellis3d")


def test_truncated_scan_is_one_quarantined_scan(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    check_truncated_scan_is_quarantined("synth4d", copy_of(synth4d.root, tmp_path), tmp_path / "out", TOKEN)


def test_bad_arrays_name_the_file(synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    adapter = Synth4dAdapter(copy_of(synth4d.root, tmp_path))
    record = adapter.record(TOKEN)
    tags = np.load(record.lidarseg_path)
    tags[4] = 30  # not a CARLA tag of the map
    np.save(record.lidarseg_path, tags)
    with pytest.raises(DataFileError, match=r"label file .*Town03/labels/10\.npy holds ids \[30\]"):
        adapter.scan(record)
    np.save(record.lidarseg_path, tags[:-1])
    with pytest.raises(DataFileError, match=r"10\.npy holds \d+ labels but its scan has \d+ points"):
        adapter.scan(record)
    np.save(record.lidarseg_path, tags.astype(np.float32))
    with pytest.raises(DataFileError, match=r"10\.npy holds float32 values; integer label ids are expected"):
        adapter.scan(record)
    np.save(record.lidar_path, np.zeros((5, 3), np.float32))
    with pytest.raises(DataFileError, match=r"10\.npy holds float32 \(5, 3\); a non-empty \(N, >=4\) float array"):
        adapter.scan(record)
    np.save(record.lidar_path, np.array([{"x": 1}], dtype=object))
    with pytest.raises(DataFileError, match=r"10\.npy cannot be read as a \.npy array"):
        adapter.scan(record)
