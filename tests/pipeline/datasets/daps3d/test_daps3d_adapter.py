"""The DAPS-3D adapter on the synthetic release: contract, DAPS-1 vs DAPS-2 by dataset.version, the
clouds/ folder, .bin and .npy files, labels through the map, the split, the engine and the bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.datasets.daps3d.adapter import Daps3dAdapter
from superflow.synth.daps3d import SyntheticDaps3d
from superflow.synth.synth4d import SyntheticSynth4d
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

TOKEN = "08_000001"


def test_contract_of_both_sets(daps3d: SyntheticDaps3d) -> None:
    first = open_dataset("daps3d", daps3d.root)  # no --version: DAPS-1
    check_adapter(first)
    assert (first.name, first.has_poses, first.class_names) == ("daps3d/daps-1", False,
                                                                ("vehicle", "human", "surface", "obstacle"))
    second = open_dataset("daps3d", daps3d.root, version="daps-2")
    check_adapter(second)
    assert second.name == "daps3d/daps-2"
    assert [s.name for s in second.scenes()] == ["38-18_7_72_90", "42-48_10_78_90", "44-18_11_15_32"]


def test_labels_and_the_fourth_value(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    adapter = Daps3dAdapter(daps3d.root)
    record = adapter.record(TOKEN)
    assert record.lidar_path.parent.name == "clouds"
    points = np.fromfile(record.lidar_path, dtype="<f4").reshape(-1, 4)
    raw = np.fromfile(record.lidarseg_path, dtype="<i4")
    assert set(np.unique(raw & 0xFFFF).tolist()) <= {0, 10, 30, 40, 50} and (raw >> 16).any()
    scan = adapter.scan(record)
    np.testing.assert_array_equal(scan.label, mapped(raw & 0xFFFF, yaml_map("daps3d", "daps3d")))
    np.testing.assert_array_equal(scan.intensity, points[:, 3])  # the "signal", stored as it is
    copy = Daps3dAdapter(copy_of(daps3d.root, tmp_path))
    for path in record_files(copy.record(TOKEN)):
        check_stamp_follows_file(copy, TOKEN, path)


def test_npy_clouds_and_labels_read_as_the_bin_ones(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    root = copy_of(daps3d.root, tmp_path)
    adapter = Daps3dAdapter(root)
    before = adapter.scan(adapter.record(TOKEN))
    cloud, labels = adapter.record(TOKEN).lidar_path, adapter.record(TOKEN).lidarseg_path
    np.save(cloud.with_suffix(".npy"), np.fromfile(cloud, dtype="<f4").reshape(-1, 4)[:, :3].astype(np.float64))
    np.save(labels.with_suffix(".npy"), np.fromfile(labels, dtype="<i4"))
    cloud.unlink()
    labels.unlink()
    adapter = Daps3dAdapter(root)
    after = adapter.scan(adapter.record(TOKEN))
    assert adapter.record(TOKEN).lidar_path.suffix == ".npy"
    np.testing.assert_array_equal(after.xyz, before.xyz)
    np.testing.assert_array_equal(after.label, before.label)
    assert not after.intensity.any()  # x, y, z only: the official parser accepts such .npy clouds


def test_dataroot_forms_and_the_set_choice(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    tokens = [s.sample_tokens for s in Daps3dAdapter(daps3d.root).scenes()]
    assert [s.sample_tokens for s in Daps3dAdapter(daps3d.root / "daps-1").scenes()] == tokens  # the set's folder
    renamed = copy_of(daps3d.root, tmp_path)
    (renamed / "daps-1").rename(renamed / "daps1")  # the spelling of the official cfgs
    assert [s.sample_tokens for s in Daps3dAdapter(renamed).scenes()] == tokens
    with pytest.raises(ConfigError, match=r"holds DAPS-2's sequences .* pass dataset.version=daps-2"):
        Daps3dAdapter(daps3d.root / "daps-2")
    with pytest.raises(ConfigError, match=r"dataset.version='daps-3': DAPS-3D has the releases \['daps-1', 'daps-2'\]"):
        open_dataset("daps3d", daps3d.root, version="daps-3")
    (renamed / "daps-2").rename(renamed / "other")
    with pytest.raises(MissingTableError, match=r"no DAPS-3D daps-2 folder: expected .*daps-2/data/NN/clouds/"):
        Daps3dAdapter(renamed, release="daps-2")


def test_official_split(daps3d: SyntheticDaps3d) -> None:
    assert [s.name for s in Daps3dAdapter(daps3d.root, split="train").scenes()] == ["00"]
    assert [s.name for s in Daps3dAdapter(daps3d.root, split="valid").scenes()] == ["08"]
    assert len(Daps3dAdapter(daps3d.root, release="daps-2", split="valid").scenes()) == 3
    with pytest.raises(ConfigError, match=r"unknown DAPS-3D daps-2 split 'train'; known: \['valid'\]"):
        Daps3dAdapter(daps3d.root, release="daps-2", split="train")


def test_engine_run(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    check_engine_run("daps3d", daps3d.root, tmp_path / "one")
    rows = check_engine_run("daps3d", daps3d.root, tmp_path / "two", "--version", "daps-2")
    assert {r["dataset"] for r in rows} == {"daps3d/daps-2"}


def test_velodyne_instead_of_clouds_names_clouds(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    root = copy_of(daps3d.root, tmp_path)
    for seq in (root / "daps-1" / "data").iterdir():
        (seq / "clouds").rename(seq / "velodyne")
    with pytest.raises(MissingTableError, match=r"holds no sequence folder NN/clouds/ \(DAPS keeps its points in "
                                                r"clouds/, not velodyne/\)"):
        Daps3dAdapter(root)


def test_wrong_layout(synth4d: SyntheticSynth4d) -> None:
    check_wrong_layout("daps3d", synth4d.root, "daps-1/data/NN/clouds/", "synth4d")


def test_truncated_scan_is_one_quarantined_scan(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    check_truncated_scan_is_quarantined("daps3d", copy_of(daps3d.root, tmp_path), tmp_path / "out", TOKEN)


def test_label_id_outside_the_map_names_the_file(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    adapter = Daps3dAdapter(copy_of(daps3d.root, tmp_path))
    record = adapter.record(TOKEN)
    raw = np.fromfile(record.lidarseg_path, dtype="<i4")
    raw[0] = 77
    raw.tofile(record.lidarseg_path)
    with pytest.raises(DataFileError, match=r"label file .*08/labels/000001\.label holds ids \[77\]"):
        adapter.scan(record)


def test_a_cloud_without_its_label_file(daps3d: SyntheticDaps3d, tmp_path: Path) -> None:
    adapter = Daps3dAdapter(copy_of(daps3d.root, tmp_path))
    adapter.record(TOKEN).lidarseg_path.unlink()
    with pytest.raises(DataFileError, match=r"08/labels/000001\.label cannot be read"):
        adapter.scan(adapter.record(TOKEN))
