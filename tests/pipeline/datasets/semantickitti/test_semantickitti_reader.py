"""SemanticKittiReader on the synthetic SemanticKITTI: sequences and splits, poses, records, labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES, LEARNING_MAP, LEARNING_MAP_INV, SPLITS
from superflow.pipeline.datasets.semantickitti.io import read_calibration, read_poses
from superflow.pipeline.datasets.semantickitti.reader import SemanticKittiReader
from superflow.synth.kitti import SyntheticKitti
from superflow.schemas.errors import ConfigError

SHARED_YAML = Path("/work/shared/data/semantic-kitti.yaml")

# learning_map of config/semantic-kitti.yaml (FORMATS.md section 1), typed again here as the oracle.
ORACLE_MAP = {
    0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 7, 32: 8, 40: 9, 44: 10, 48: 11,
    49: 12, 50: 13, 51: 14, 52: 0, 60: 9, 70: 15, 71: 16, 72: 17, 80: 18, 81: 19, 99: 0, 252: 1, 253: 7,
    254: 6, 255: 8, 256: 5, 257: 5, 258: 4, 259: 5,
}


def test_sequences_and_official_split(synthetic_kitti: SyntheticKitti) -> None:
    reader = SemanticKittiReader(synthetic_kitti.root)
    assert reader.sequences() == ("00", "08", "11")
    assert reader.sequences("train") == ("00",)
    assert reader.sequences("valid") == ("08",)
    assert reader.sequences("test") == ("11",)
    assert SPLITS["train"] == ("00", "01", "02", "03", "04", "05", "06", "07", "09", "10")
    assert SPLITS["valid"] == ("08",)
    assert SPLITS["test"] == tuple(f"{i}" for i in range(11, 22))  # 21 included, unlike SLidR's loader
    with pytest.raises(ConfigError, match="known"):
        reader.sequences("val")
    # The folder holding dataset/ is accepted too.
    assert SemanticKittiReader(synthetic_kitti.root.parent).root == synthetic_kitti.root


def test_lidar_poses_round_trip_through_the_cam0_convention(synthetic_kitti: SyntheticKitti) -> None:
    reader = SemanticKittiReader(synthetic_kitti.root)
    for sequence in synthetic_kitti.sequences:
        truth = synthetic_kitti.lidar_poses[sequence]
        scans = list(reader.scans(sequence))
        got = np.stack([s.global_from_lidar for s in scans])
        np.testing.assert_allclose(got, truth, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got[0], np.eye(4), rtol=0, atol=1e-12)
        # The file itself holds cam0 poses: line i = Tr @ velo(0)_from_velo(i) @ inv(Tr).
        folder = synthetic_kitti.root / "sequences" / sequence
        tr = read_calibration(folder / "calib.txt")["Tr"]
        np.testing.assert_allclose(tr, synthetic_kitti.cam0_from_velo, rtol=0, atol=1e-12)
        cam0 = read_poses(folder / "poses.txt")
        expected = synthetic_kitti.cam0_from_velo @ truth @ np.linalg.inv(synthetic_kitti.cam0_from_velo)
        np.testing.assert_allclose(cam0, expected, rtol=0, atol=1e-9)
        assert np.linalg.norm(truth[-1][:3, 3]) > 0.5  # the ego moved, so the test can fail


def test_records(synthetic_kitti: SyntheticKitti) -> None:
    reader = SemanticKittiReader(synthetic_kitti.root)
    first, second = reader.scans("08")
    assert (first.token, second.token) == ("08_000000", "08_000001")
    assert (first.prev_token, first.next_token) == ("", "08_000001")
    assert (second.prev_token, second.next_token) == ("08_000000", "")
    assert (first.timestamp_us, second.timestamp_us) == (0, 100_000)
    assert first.velodyne_path == synthetic_kitti.root / "sequences" / "08" / "velodyne" / "000000.bin"
    assert first.label_path == synthetic_kitti.root / "sequences" / "08" / "labels" / "000000.label"
    assert first.dataset == "semantickitti" and first.sequence == "08" and first.index == 0
    assert all(s.label_path is None for s in reader.scans("11"))  # test sequences ship no labels
    points = reader.read_scan(first.velodyne_path)
    assert points.dtype == np.float32 and points.shape[1] == 4 and len(points) > 1000


def test_labels_follow_the_learning_map(synthetic_kitti: SyntheticKitti) -> None:
    reader = SemanticKittiReader(synthetic_kitti.root)
    seen: set[int] = set()
    for sequence in ("00", "08"):
        for scan in reader.scans(sequence):
            raw = np.fromfile(scan.label_path, dtype="<u4")
            n = len(reader.read_scan(scan.velodyne_path))
            labels = reader.read_labels(scan.label_path, n)
            expected = np.array([ORACLE_MAP[int(v) & 0xFFFF] for v in raw], dtype=np.uint8)
            np.testing.assert_array_equal(labels, expected)
            seen |= set(np.unique(raw & 0xFFFF).tolist())
    # Moving classes and lane marking are folded into their learning class, not ignored.
    assert {40, 60, 252} <= seen


def test_class_names_and_maps_agree() -> None:
    assert len(CLASS_NAMES) == 19 and CLASS_NAMES[0] == "car" and CLASS_NAMES[-1] == "traffic-sign"
    assert dict(LEARNING_MAP) == ORACLE_MAP
    for learned, raw in LEARNING_MAP_INV.items():
        assert LEARNING_MAP[raw] == learned


def test_constants_match_the_shared_yaml() -> None:
    if not SHARED_YAML.is_file():
        pytest.skip(f"{SHARED_YAML} is not available on this machine")
    doc = yaml.safe_load(SHARED_YAML.read_text())
    assert dict(LEARNING_MAP) == doc["learning_map"]
    assert dict(LEARNING_MAP_INV) == doc["learning_map_inv"]
    names = [doc["labels"][doc["learning_map_inv"][c]] for c in range(1, 20)]
    assert list(CLASS_NAMES) == names
    for split, numbers in doc["split"].items():
        assert SPLITS[split] == tuple(f"{n:02d}" for n in numbers)


def test_custom_learning_map(synthetic_kitti: SyntheticKitti) -> None:
    cars_only = {raw: (1 if learned == 1 else 0) for raw, learned in LEARNING_MAP.items()}
    reader = SemanticKittiReader(synthetic_kitti.root, learning_map=cars_only, class_names=["car"])
    scan = next(reader.scans("00"))
    labels = reader.read_labels(scan.label_path, len(reader.read_scan(scan.velodyne_path)))
    assert set(np.unique(labels).tolist()) <= {0, 1} and reader.class_names == ("car",)
    with pytest.raises(ConfigError, match="class_names"):
        SemanticKittiReader(synthetic_kitti.root, learning_map=cars_only)
    with pytest.raises(ConfigError, match="reaches class 19"):
        SemanticKittiReader(synthetic_kitti.root, learning_map=LEARNING_MAP, class_names=["car"])
    with pytest.raises(ConfigError, match="learning_map entry"):
        SemanticKittiReader(synthetic_kitti.root, learning_map={10: 300}, class_names=["car"])
