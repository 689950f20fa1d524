"""The RELLIS-3D adapter on the synthetic release: contract, the organised grid's zero points and rings,
labels through the official map, poses inv(Tr) P Tr, the pt_*.lst splits, and the engine."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.rellis3d.adapter import Rellis3dAdapter
from superflow.synth.rellis3d import SyntheticRellis3d, write_synthetic_rellis3d
from superflow.schemas.errors import ConfigError
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file, record_files
from tests.pipeline.datasets.scan_folder_checks import check_engine_run, mapped, open_dataset, yaml_map
from tests.pipeline.datasets.scan_folder_fixtures import copy_of


def test_contract(rellis3d: SyntheticRellis3d) -> None:
    adapter = open_dataset("rellis3d", rellis3d.root)
    check_adapter(adapter, max_samples=3)
    assert (adapter.name, adapter.has_poses, adapter.num_beams) == ("rellis3d", True, 64)
    assert adapter.class_names[:3] == ("grass", "tree", "pole") and len(adapter.class_names) == 14


def test_stamps_follow_every_file_read(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    adapter = Rellis3dAdapter(root, split="train")
    token = adapter.scenes()[0].sample_tokens[0]
    for path in (*record_files(adapter.record(token)), root / "00000" / "poses.txt", root / "00000" / "calib.txt",
                 root / "pt_train.lst"):
        check_stamp_follows_file(adapter, token, path)


def test_zero_points_are_dropped_and_rings_kept(rellis3d: SyntheticRellis3d) -> None:
    """Known answer: the file's organised grid, minus its all-zero cells; ring = cell index % 64."""
    adapter = Rellis3dAdapter(rellis3d.root)
    record = adapter.record("00001_000103")
    grid = np.fromfile(record.lidar_path, dtype="<f4").reshape(-1, 4)
    raw = np.fromfile(record.lidarseg_path, dtype="<u4")
    assert len(grid) == 64 * 64
    returns = np.flatnonzero(np.any(grid[:, :3] != 0, axis=1))
    assert 0 < len(returns) < len(grid)  # the trap is in the file: no-return cells as zero points
    scan = adapter.scan(record)
    np.testing.assert_array_equal(scan.xyz, grid[returns, :3])
    np.testing.assert_array_equal(scan.intensity, grid[returns, 3])
    assert scan.intensity.max() < 0.02  # raw / 65535, stored as it is
    np.testing.assert_array_equal(scan.ring, returns % 64)
    np.testing.assert_array_equal(scan.label, mapped(raw[returns] & 0xFFFF, yaml_map("rellis3d", "rellis3d")))
    assert set(np.unique(raw[np.setdiff1d(np.arange(len(grid)), returns)]).tolist()) == {0}


def test_poses_and_times(rellis3d: SyntheticRellis3d) -> None:
    adapter = Rellis3dAdapter(rellis3d.root)
    for scene in adapter.scenes():
        for token in scene.sample_tokens:
            record = adapter.record(token)
            number = int(token.rsplit("_", 1)[1])
            np.testing.assert_allclose(record.global_from_lidar, rellis3d.lidar_poses[scene.name][number], atol=1e-9)
            assert record.timestamp_us == number * 100_000
    assert [s.sample_tokens for s in adapter.scenes()][0] == ("00000_000100", "00000_000101", "00000_000103")


def test_without_calib_the_poses_are_lidar_poses(tmp_path: Path) -> None:
    data = write_synthetic_rellis3d(tmp_path, scan_numbers=(0, 2), columns=16, calib=False)
    adapter = Rellis3dAdapter(data.root)
    np.testing.assert_allclose(adapter.record("00000_000002").global_from_lidar, data.lidar_poses["00000"][2],
                               atol=1e-12)


def test_official_splits(rellis3d: SyntheticRellis3d) -> None:
    tokens = {split: [t for s in Rellis3dAdapter(rellis3d.root, split=split).scenes() for t in s.sample_tokens]
              for split in ("train", "valid", "test")}
    assert tokens == {"train": ["00000_000100", "00000_000101", "00000_000103"],
                      "valid": ["00001_000101", "00001_000103"], "test": ["00001_000100"]}
    with pytest.raises(ConfigError, match=r"unknown RELLIS-3D split 'val'.*pt_val\.lst"):
        Rellis3dAdapter(rellis3d.root, split="val")
    with pytest.raises(ConfigError, match=r"names sequences \['00000'\].* in split valid"):
        Rellis3dAdapter(rellis3d.root, split="valid", scenes=("00000",))
    only = Rellis3dAdapter(rellis3d.root, scenes=("00001",))
    assert [s.name for s in only.scenes()] == ["00001"]


def test_label_config_choice(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"not a label config of rellis3d \(packaged: rellis3d\)"):
        Rellis3dAdapter(rellis3d.root, label_config="all-classes")
    text = (Path(__file__).resolve().parents[4] / "pipeline/datasets/rellis3d/rellis3d.yaml").read_text()
    own = tmp_path / "mine.yaml"  # a user's map: grass, tree only, everything else ignored
    own.write_text(text.split("learning_map:")[0] + "learning_map: {" + ", ".join(
        f"{k}: {1 if k == 3 else 2 if k == 4 else 0}" for k in yaml_map("rellis3d", "rellis3d")) +
        "}\nlearning_map_inv: {0: 0, 1: 3, 2: 4}\n")
    adapter = Rellis3dAdapter(rellis3d.root, label_config=str(own))
    assert adapter.class_names == ("grass", "tree")
    assert adapter.scan(adapter.record("00000_000100")).label.max() == 2


def test_engine_run(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    rows = check_engine_run("rellis3d", rellis3d.root, tmp_path / "out", "dataset.split=train")
    assert [r["scene_name"] for r in rows] == ["00000"] * 3
