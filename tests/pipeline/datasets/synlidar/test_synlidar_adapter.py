"""The SynLiDAR adapter on the synthetic release: contract, the instance bits masked off, the three
packaged maps, GIPSO's split, the engine and the bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.synlidar.adapter import SynLidarAdapter
from superflow.synth.daps3d import SyntheticDaps3d
from superflow.synth.synlidar import SyntheticSynLidar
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

TOKEN = "01_000002"


def test_contract(synlidar: SyntheticSynLidar, tmp_path: Path) -> None:
    adapter = open_dataset("synlidar", synlidar.root)
    check_adapter(adapter)
    assert (adapter.name, adapter.has_poses, len(adapter.class_names)) == ("synlidar", False, 19)
    assert [s.name for s in adapter.scenes()] == ["00", "01", "04"]
    np.testing.assert_array_equal(adapter.record(TOKEN).global_from_lidar, np.eye(4))  # no poses: the identity
    copy = SynLidarAdapter(copy_of(synlidar.root, tmp_path))
    for path in record_files(copy.record(TOKEN)):
        check_stamp_follows_file(copy, TOKEN, path)


@pytest.mark.parametrize("config, classes", [("synlidar-19", 19), ("synlidar-cosmix", 19), ("synlidar-7", 7)])
def test_labels_through_each_packaged_map(synlidar: SyntheticSynLidar, config: str, classes: int) -> None:
    """Known answer: (raw & 0xFFFF) through the YAML's map; the file's upper 16 bits do hold instances."""
    adapter = SynLidarAdapter(synlidar.root, label_config=config)
    record = adapter.record(TOKEN)
    points = np.fromfile(record.lidar_path, dtype="<f4").reshape(-1, 4)
    raw = np.fromfile(record.lidarseg_path, dtype="<u4")
    assert (raw >> 16).any()  # the trap is in the file
    scan = adapter.scan(record)
    np.testing.assert_array_equal(scan.label, mapped(raw & 0xFFFF, yaml_map("synlidar", config)))
    np.testing.assert_array_equal(scan.xyz, points[:, :3])
    np.testing.assert_array_equal(scan.intensity, points[:, 3])
    assert len(adapter.class_names) == classes and not scan.ring.any()


def test_the_maps_differ_where_their_sources_do(synlidar: SyntheticSynLidar) -> None:
    record = SynLidarAdapter(synlidar.root).record(TOKEN)
    raw = np.fromfile(record.lidarseg_path, dtype="<u4") & 0xFFFF
    labels = {c: SynLidarAdapter(synlidar.root, label_config=c).scan(record).label
              for c in ("synlidar-19", "synlidar-cosmix")}
    pickup_or_crowd = np.isin(raw, (2, 15))
    assert pickup_or_crowd.any()
    assert (labels["synlidar-cosmix"][pickup_or_crowd] == 0).all() and labels["synlidar-19"][pickup_or_crowd].all()
    np.testing.assert_array_equal(labels["synlidar-cosmix"][~pickup_or_crowd], labels["synlidar-19"][~pickup_or_crowd])


def test_gipso_split(synlidar: SyntheticSynLidar) -> None:
    assert [s.name for s in SynLidarAdapter(synlidar.root, split="train").scenes()] == ["01"]
    assert [s.name for s in SynLidarAdapter(synlidar.root, split="validation").scenes()] == ["00", "04"]
    with pytest.raises(ConfigError, match=r"unknown SynLiDAR split 'val'.*GIPSO's full-set split"):
        SynLidarAdapter(synlidar.root, split="val")
    with pytest.raises(ConfigError, match=r"names scenes \['01'\].* in split validation"):
        SynLidarAdapter(synlidar.root, split="validation", scenes=("01",))


def test_engine_run_with_another_map(synlidar: SyntheticSynLidar, tmp_path: Path) -> None:
    rows = check_engine_run("synlidar", synlidar.root, tmp_path / "out", "dataset.label_config=synlidar-7",
                            "dataset.split=validation")
    assert {r["scene_name"] for r in rows} == {"00", "04"}


def test_wrong_layout(daps3d: SyntheticDaps3d) -> None:
    check_wrong_layout("synlidar", daps3d.root / "daps-1", "NN/velodyne/", "daps3d")


def test_truncated_scan_is_one_quarantined_scan(synlidar: SyntheticSynLidar, tmp_path: Path) -> None:
    check_truncated_scan_is_quarantined("synlidar", copy_of(synlidar.root, tmp_path), tmp_path / "out", TOKEN)


def test_label_id_outside_the_map_names_the_file(synlidar: SyntheticSynLidar, tmp_path: Path) -> None:
    adapter = SynLidarAdapter(copy_of(synlidar.root, tmp_path))
    record = adapter.record(TOKEN)
    raw = np.fromfile(record.lidarseg_path, dtype="<u4")
    raw[3] = (5 << 16) | 33  # instance 5 of a class SynLiDAR does not have
    raw.tofile(record.lidarseg_path)
    with pytest.raises(DataFileError, match=r"label file .*01/labels/000002\.label holds ids \[33\]"):
        adapter.scan(record)


def test_unlabelled_sequence_and_missing_label_file(synlidar: SyntheticSynLidar, tmp_path: Path) -> None:
    root = copy_of(synlidar.root, tmp_path)
    for path in (root / "04" / "labels").iterdir():
        path.unlink()
    (root / "04" / "labels").rmdir()
    (root / "01" / "labels" / "000002.label").unlink()
    adapter = SynLidarAdapter(root)
    record = adapter.record("04_000000")
    assert record.lidarseg_path is None and not adapter.scan(record).label.any()
    with pytest.raises(DataFileError, match=r"01/labels/000002\.label cannot be read"):
        adapter.scan(adapter.record(TOKEN))
