"""The SemanticPOSS adapter on the synthetic root: the contract, the 13-class map with instance bits
stripped, the beam of every point from the tag, no poses, the official split, the stamps."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.datasets.semanticposs.adapter import SemanticPossAdapter, rings_from_rows
from superflow.schemas.errors import ConfigError
from superflow.synth.semanticposs import SyntheticPoss
from tests.pipeline.datasets.adapter_contract import bump_mtime, check_adapter, check_stamp_follows_file, record_files

# DATASETS.md section 5's table (COSMIX train id + 1; 0 = ignore), typed again here as the oracle.
ORACLE = {0: 0, 1: 0, 2: 0, 3: 0, 4: 1, 5: 1, 6: 2, 7: 3, 8: 4, 9: 5, 10: 6, 11: 6, 12: 6, 13: 7, 14: 8, 15: 9,
          16: 10, 17: 11, 18: 0, 19: 0, 20: 0, 21: 12, 22: 13}
CLASSES = ("person", "rider", "car", "trunk", "plants", "traffic-sign", "pole", "trashcan", "building", "cone/stone",
           "fence", "bike", "ground")


def _open(root: Path, **options: object) -> SemanticPossAdapter:
    return open_adapter(adapter_entry("semanticposs"), str(root), "", **options)


def test_the_adapter_meets_the_contract(synthetic_poss: SyntheticPoss) -> None:
    adapter = _open(synthetic_poss.root)
    check_adapter(adapter)
    assert adapter.name == "semanticposs" and not adapter.has_poses and not adapter.has_cameras
    assert adapter.class_names == CLASSES
    assert [s.name for s in adapter.scenes()] == ["00", "03"]


def test_labels_follow_the_map_without_the_instance_bits(synthetic_poss: SyntheticPoss) -> None:
    adapter = _open(synthetic_poss.root)
    for token in ("00_000000", "03_000001"):
        record = adapter.record(token)
        words = np.fromfile(record.lidarseg_path, dtype="<i4")
        assert (words >> 16).any()
        expected = np.array([ORACLE[int(w) & 0xFFFF] for w in words], dtype=np.uint8)
        np.testing.assert_array_equal(adapter.scan(record).label, expected)


def test_rings_come_from_the_tag_lowest_beam_zero(synthetic_poss: SyntheticPoss) -> None:
    adapter = _open(synthetic_poss.root)
    record = adapter.record("00_000001")
    scan = adapter.scan(record)
    tag = np.fromfile(synthetic_poss.root / "sequences" / "00" / "tag" / "000001.tag", dtype=np.uint8)
    rows = np.flatnonzero(tag) // synthetic_poss.columns
    np.testing.assert_array_equal(scan.ring, 39 - rows)  # the writer stores the top beam in row 0
    elevation = np.arctan2(scan.xyz[:, 2], np.hypot(scan.xyz[:, 0], scan.xyz[:, 1]))
    medians = [np.median(elevation[scan.ring == r]) for r in np.unique(scan.ring)]
    assert np.all(np.diff(medians) > 0) and scan.ring.max() == 39


def test_rings_from_rows_in_either_orientation() -> None:
    rows = np.array([0, 0, 5, 39, 39])
    up = np.array([[10.0, 0.0, -2.0], [10.0, 1.0, -2.0], [10.0, 0.0, 0.0], [10.0, 0.0, 1.0], [9.0, 0.0, 1.0]])
    np.testing.assert_array_equal(rings_from_rows(rows, up), rows)  # row 0 already the lowest
    down = up * np.array([1.0, 1.0, -1.0])
    np.testing.assert_array_equal(rings_from_rows(rows, down), 39 - rows)
    np.testing.assert_array_equal(rings_from_rows(np.array([7, 7]), up[:2]), [7, 7])  # one row: as stored


def test_no_poses_times_at_ten_hertz(synthetic_poss: SyntheticPoss) -> None:
    adapter = _open(synthetic_poss.root)
    second = adapter.record("03_000001")
    np.testing.assert_array_equal(second.global_from_lidar, np.eye(4))
    assert (second.timestamp_us, second.prev_sample_token, second.prev_timestamp_us) == (100_000, "03_000000", 0)
    assert synthetic_poss.lidar_poses["03"][1][0, 3] > 0.3  # the ego did move: identity is no pose


@pytest.mark.parametrize("split, sequences", [("train", ["00"]), ("valid", ["03"])])
def test_official_split(synthetic_poss: SyntheticPoss, split: str, sequences: list[str]) -> None:
    assert [s.name for s in _open(synthetic_poss.root, split=split).scenes()] == sequences


def test_unknown_split_and_scene(synthetic_poss: SyntheticPoss) -> None:
    with pytest.raises(ConfigError, match=r"unknown SemanticPOSS split 'test'; known: \['train', 'valid'\]"):
        _open(synthetic_poss.root, split="test")
    with pytest.raises(ConfigError, match=r"names sequences \['02'\]"):
        _open(synthetic_poss.root, scenes=("02",))


def test_stamps_follow_points_labels_and_tag_not_poses(synthetic_poss: SyntheticPoss, tmp_path: Path) -> None:
    root = tmp_path / "dataset"
    shutil.copytree(synthetic_poss.root, root)
    adapter = SemanticPossAdapter(root)
    record = adapter.record("00_000000")
    folder = root / "sequences" / "00"
    for path in (*record_files(record), folder / "tag" / "000000.tag"):
        check_stamp_follows_file(adapter, "00_000000", path)
    before = adapter.input_stamp("00_000000")
    for unread in ("poses.txt", "calib.txt"):
        bump_mtime(folder / unread)
    assert adapter.input_stamp("00_000000") == before


def test_a_user_label_config(synthetic_poss: SyntheticPoss, tmp_path: Path) -> None:
    path = tmp_path / "ground-only.yaml"
    names = "".join(f"  {raw}: id{raw}\n" for raw in ORACLE)
    mapping = "".join(f"  {raw}: {1 if raw == 22 else 0}\n" for raw in ORACLE)
    inverse = "learning_map_inv:\n  0: 0\n  1: 22\n"
    path.write_text(f"dataset: semanticposs\nlabels:\n{names}learning_map:\n{mapping}{inverse}")
    adapter = _open(synthetic_poss.root, label_config=str(path))
    assert adapter.class_names == ("id22",)
    label = adapter.scan(adapter.record("00_000000")).label
    assert set(np.unique(label).tolist()) == {0, 1}
