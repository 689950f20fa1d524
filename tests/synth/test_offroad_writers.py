"""The synthetic RELLIS-3D, SynLiDAR, DAPS-3D and Synth4D writers: the files are what each format says
(names, byte sizes, dtypes, the traps), the same seed gives the same bytes, bad arguments are refused."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from superflow.schemas.errors import ConfigError
from superflow.synth.daps3d import write_synthetic_daps3d
from superflow.synth.rellis3d import write_synthetic_rellis3d
from superflow.synth.synlidar import write_synthetic_synlidar
from superflow.synth.synth4d import write_synthetic_synth4d


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_rellis3d_format(tmp_path: Path) -> None:
    data = write_synthetic_rellis3d(tmp_path, sequences=("00000", "00002"), scan_numbers=(3, 5), columns=32)
    folder = data.root / "00002"
    assert sorted(p.name for p in (folder / "os1_cloud_node_kitti_bin").iterdir()) == ["000003.bin", "000005.bin"]
    raw = (folder / "os1_cloud_node_kitti_bin" / "000005.bin").read_bytes()
    assert len(raw) == 64 * 32 * 16  # the whole organised grid, 4 float32 a cell
    grid = np.frombuffer(raw, dtype="<f4").reshape(-1, 4)
    zero = ~np.any(grid[:, :3] != 0, axis=1)
    assert zero.any() and (~zero).any() and (grid[zero, 3] == 0).all()
    assert 0.0 <= grid[:, 3].min() and grid[:, 3].max() <= 1200 / 65535
    labels = np.fromfile(folder / "os1_cloud_node_semantickitti_label_id" / "000005.label", dtype="<u4")
    assert labels.shape == (64 * 32,) and (labels[zero] == 0).all() and not (labels >> 16).any()
    assert len((folder / "poses.txt").read_text().splitlines()) == 6  # lines for scans 0..5
    assert [line.split(":")[0] for line in (folder / "calib.txt").read_text().splitlines()] == ["P0", "Tr"]
    lists = {name: (data.root / name).read_text().splitlines() for name in ("pt_train.lst", "pt_val.lst", "pt_test.lst")}
    assert lists["pt_test.lst"] == ["00002/os1_cloud_node_kitti_bin/000003.bin "
                                    "00002/os1_cloud_node_semantickitti_label_id/000003.label"]
    assert len(lists["pt_train.lst"]) == 2 and len(lists["pt_val.lst"]) == 1


def test_synlidar_format(tmp_path: Path) -> None:
    data = write_synthetic_synlidar(tmp_path, sequences=("07",), scans_per_sequence=2, columns=32)
    folder = data.root / "07"
    assert sorted(p.name for p in (folder / "velodyne").iterdir()) == ["000000.bin", "000001.bin"]
    points = np.fromfile(folder / "velodyne" / "000001.bin", dtype="<f4")
    assert points.size % 4 == 0 and np.any(points.reshape(-1, 4)[:, :3] != 0, axis=1).all()  # returns only
    labels = np.fromfile(folder / "labels" / "000001.label", dtype="<u4")
    assert labels.shape == (points.size // 4,) and (labels & 0xFFFF).max() <= 32 and (labels >> 16).any()


def test_daps3d_format(tmp_path: Path) -> None:
    data = write_synthetic_daps3d(tmp_path, sequences=("03",), scans_per_sequence=1, columns=32, daps2=True)
    seq = data.root / "daps-1" / "data" / "03"
    assert sorted(p.name for p in seq.iterdir()) == ["clouds", "labels"]  # clouds/, not velodyne/
    cloud = np.fromfile(seq / "clouds" / "000000.bin", dtype="<f4").reshape(-1, 4)
    labels = np.fromfile(seq / "labels" / "000000.label", dtype="<i4")
    assert labels.shape == (len(cloud),) and set(np.unique(labels & 0xFFFF).tolist()) <= {0, 10, 30, 40, 50}
    assert 20 < np.median(cloud[:, 3]) < 60  # an Ouster-like "signal", not a 0..1 remission
    assert (data.root / "daps-1" / "params.yml").is_file()
    assert sorted(p.name for p in (data.root / "daps-2" / "data").iterdir()) == sorted(data.scans["daps-2"])


def test_synth4d_format(tmp_path: Path) -> None:
    data = write_synthetic_synth4d(tmp_path, towns=("Town06",), frame_ids=(9, 10), columns=32)
    town = data.root / "kitti_synth" / "Town06"
    for sub in ("velodyne", "labels", "calib"):
        assert sorted(p.name for p in (town / sub).iterdir()) == ["10.npy", "9.npy"]  # unpadded, as the loaders
    points, tags = np.load(town / "velodyne" / "10.npy"), np.load(town / "labels" / "10.npy")
    assert (points.dtype, points.shape[1], tags.dtype, tags.shape) == (np.float32, 4, np.uint32, (len(points),))
    assert tags.max() <= 22 and np.load(town / "calib" / "10.npy").shape == (4, 4)
    with open(data.root / "splits" / "kitti_synth" / "training_split.pkl", "rb") as handle:
        split = pickle.load(handle)  # noqa: S301 - the file this test's writer just wrote
    assert list(split) == ["Town06"] and split["Town06"].dtype == np.int64 and split["Town06"].tolist() == [9]


WRITERS: dict[str, Callable[..., Any]] = {
    "rellis3d": lambda out, seed: write_synthetic_rellis3d(out, scan_numbers=(0, 1), columns=16, seed=seed),
    "synlidar": lambda out, seed: write_synthetic_synlidar(out, scans_per_sequence=1, columns=16, seed=seed),
    "daps3d": lambda out, seed: write_synthetic_daps3d(out, scans_per_sequence=1, columns=16, seed=seed, daps2=True),
    "synth4d": lambda out, seed: write_synthetic_synth4d(out, frame_ids=(0, 1), columns=16, seed=seed),
}


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_same_seed_same_bytes(name: str, tmp_path: Path) -> None:
    a = _files(WRITERS[name](tmp_path / "a", 3).root)
    assert a == _files(WRITERS[name](tmp_path / "b", 3).root)
    assert a != _files(WRITERS[name](tmp_path / "c", 4).root)


@pytest.mark.parametrize("call, message", [
    (lambda out: write_synthetic_rellis3d(out, sequences=("00000",)), "two or more distinct five-digit"),
    (lambda out: write_synthetic_rellis3d(out, scan_numbers=(1,)), "two or more scan numbers"),
    (lambda out: write_synthetic_synlidar(out, sequences=("7",)), "distinct two-digit"),
    (lambda out: write_synthetic_synlidar(out, columns=4), "8..4096 columns"),
    (lambda out: write_synthetic_daps3d(out, scans_per_sequence=0), "scans_per_sequence >= 1"),
    (lambda out: write_synthetic_synth4d(out, sensor_set="kitti"), "sensor_set must be one of"),
    (lambda out: write_synthetic_synth4d(out, frame_ids=(3,)), "two or more frame ids"),
])
def test_bad_arguments(call: Callable[[Path], Any], message: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=message):
        call(tmp_path)
