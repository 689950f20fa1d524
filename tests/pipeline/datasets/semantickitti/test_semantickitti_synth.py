"""The synthetic SemanticKITTI writer: layout, frames, label encoding, determinism, bad arguments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.semantickitti.constants import LEARNING_MAP
from superflow.pipeline.datasets.semantickitti.io import read_calibration, read_times
from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti
from superflow.schemas.errors import ConfigError

THINGS = {10, 11, 13, 15, 16, 18, 20, 30, 31, 32, 252, 253, 254, 255, 256, 257, 258, 259}


def test_layout(synthetic_kitti: SyntheticKitti) -> None:
    root = synthetic_kitti.root
    assert root.name == "dataset"
    for sequence in ("00", "08", "11"):
        folder = root / "sequences" / sequence
        assert sorted(p.name for p in (folder / "velodyne").iterdir()) == ["000000.bin", "000001.bin"]
        assert (folder / "labels").is_dir() == (sequence != "11")
        assert set(read_calibration(folder / "calib.txt")) == {"P0", "P1", "P2", "P3", "Tr"}
        np.testing.assert_array_equal(read_times(folder / "times.txt"), [0.0, 0.1])


def test_velodyne_frame_and_remission(synthetic_kitti: SyntheticKitti) -> None:
    folder = synthetic_kitti.root / "sequences" / "00"
    points = np.fromfile(folder / "velodyne" / "000000.bin", dtype="<f4").reshape(-1, 4)
    raw = np.fromfile(folder / "labels" / "000000.label", dtype="<u4")
    assert 0.0 <= points[:, 3].min() and points[:, 3].max() <= 1.0
    road = (raw & 0xFFFF) == 40
    # z up, 1.73 m above a flat ground: road returns lie at z = -1.73 (1 cm range noise).
    np.testing.assert_allclose(np.median(points[road, 2]), -1.73, atol=0.02)
    # x forward: the ego drives along +x, so scan 1's origin sits ahead of scan 0's.
    assert synthetic_kitti.lidar_poses["00"][1][0, 3] > 0.3


def test_label_encoding(synthetic_kitti: SyntheticKitti) -> None:
    raw = np.fromfile(synthetic_kitti.root / "sequences" / "08" / "labels" / "000000.label", dtype="<u4")
    semantic, instance = raw & 0xFFFF, raw >> 16
    assert set(np.unique(semantic).tolist()) <= set(LEARNING_MAP)
    is_thing = np.isin(semantic, list(THINGS))
    assert (instance[~is_thing] == 0).all() and (instance[is_thing] > 0).all()


def _files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_same_seed_same_bytes_32_beams_and_a_shorter_rerun(tmp_path: Path) -> None:
    kwargs = dict(sequences=("03",), scans_per_sequence=2, azimuth_steps=64, beams=32)
    a = write_synthetic_kitti(tmp_path / "a", seed=5, **kwargs)
    b = write_synthetic_kitti(tmp_path / "b", seed=5, **kwargs)
    assert _files(a.root) == _files(b.root)
    for rel in _files(a.root):
        assert (a.root / rel).read_bytes() == (b.root / rel).read_bytes(), rel
    points = np.fromfile(a.root / "sequences" / "03" / "velodyne" / "000000.bin", dtype="<f4").reshape(-1, 4)
    assert 0 < len(points) <= 32 * 64
    # A shorter rerun drops the scans the new poses.txt no longer covers, and keeps scan 0 as it was.
    write_synthetic_kitti(tmp_path / "b", seed=5, **{**kwargs, "scans_per_sequence": 1})
    folder = b.root / "sequences" / "03"
    assert [p.name for p in (folder / "velodyne").iterdir()] == ["000000.bin"]
    assert [p.name for p in (folder / "labels").iterdir()] == ["000000.label"]
    assert (folder / "velodyne" / "000000.bin").read_bytes() == points.tobytes()


@pytest.mark.parametrize("kwargs, message", [
    ({"sequences": ("8",)}, "two-digit"),
    ({"sequences": ("00", "00")}, "two-digit"),
    ({"scans_per_sequence": 0}, "scans_per_sequence"),
    ({"beams": 16}, "beams must be 64"),
    ({"azimuth_steps": 8}, "azimuth_steps"),
])
def test_bad_arguments(tmp_path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        write_synthetic_kitti(tmp_path, **kwargs)
