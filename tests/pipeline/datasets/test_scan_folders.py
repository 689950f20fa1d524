"""`scan_folders`: numbered files in number order, records of listed scans, rigid poses, safe `.npy`
loaders, split selection; and the catalog's index files, each specific to its own dataset's layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import CalibrationError, DataFileError, MissingRecordError, MissingTableError
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterOptions, index_signature, release_choice
from superflow.pipeline.datasets.scan_folders import (
    ScanFiles,
    ScanFolders,
    check_rigid,
    npy_labels,
    npy_points,
    numbered_files,
    select_scenes,
)
from superflow.synth.daps3d import SyntheticDaps3d
from superflow.synth.kitti import write_synthetic_kitti
from superflow.synth.rellis3d import SyntheticRellis3d
from superflow.synth.synlidar import SyntheticSynLidar
from superflow.synth.synth4d import SyntheticSynth4d
from superflow.schemas.errors import ConfigError
from tests.conftest import TinyWorld


def test_numbered_files_sort_by_number_and_refuse_a_number_twice(tmp_path: Path) -> None:
    for name in ("10.npy", "2.npy", "000003.npy", "notes.txt", "x1.npy"):
        (tmp_path / name).write_bytes(b"")
    assert {n: p.name for n, p in numbered_files(tmp_path, (".npy",)).items()} == {
        2: "2.npy", 3: "000003.npy", 10: "10.npy"}
    assert list(numbered_files(tmp_path, (".npy",))) == [2, 3, 10]
    (tmp_path / "0010.npy").write_bytes(b"")
    with pytest.raises(MissingTableError, match=r"are both scan 10; keep one"):
        numbered_files(tmp_path, (".npy",))
    with pytest.raises(MissingTableError, match="is not a folder"):
        numbered_files(tmp_path / "absent", (".npy",))


def test_records_of_listed_scans(tmp_path: Path) -> None:
    scans = {"b": [ScanFiles("b", 7, tmp_path / "7.bin", None)],
             "a": [ScanFiles("a", n, tmp_path / f"{n}.bin", tmp_path / f"{n}.label") for n in (12, 3, 5)],
             "empty": []}
    index = ScanFolders("toy", tmp_path, scans, period_us=50_000)
    assert [(s.name, s.sample_tokens) for s in index.scenes()] == [("a", ("a_000003", "a_000005", "a_000012")),
                                                                   ("b", ("b_000007",))]
    record = index.record("a_000005")
    assert (record.prev_sample_token, record.prev_timestamp_us, record.timestamp_us, record.next_sample_token,
            record.next_timestamp_us) == ("a_000003", 150_000, 250_000, "a_000012", 600_000)
    np.testing.assert_array_equal(record.global_from_lidar, np.eye(4))
    assert index.record("b_000007").lidarseg_path is None
    assert index.stamp("a_000003", tmp_path / "poses.txt") == {
        "files": [("3.bin", None, None), ("3.label", None, None), ("poses.txt", None, None)], "number": 3}
    with pytest.raises(MissingRecordError, match="'a_000004' is not among the selected scans"):
        index.record("a_000004")


def test_check_rigid() -> None:
    pose = np.eye(4)
    pose[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(check_rigid(pose, "here"), pose)
    for bad in (np.diag([2.0, 1.0, 1.0, 1.0]), np.diag([-1.0, 1.0, 1.0, 1.0]), np.full((4, 4), np.nan)):
        with pytest.raises(CalibrationError, match="here is not a rigid transform"):
            check_rigid(bad, "here")
    shear = np.eye(4)
    shear[3, 0] = 1.0
    with pytest.raises(CalibrationError):
        check_rigid(shear, "here")


def test_npy_loaders(tmp_path: Path) -> None:
    path = tmp_path / "a.npy"
    np.save(path, np.arange(15, dtype=np.float64).reshape(3, 5))
    np.testing.assert_array_equal(npy_points(path, what="scan"), np.arange(15).reshape(3, 5)[:, :4])
    assert npy_points(path, what="scan").dtype == np.float32
    np.save(path, np.arange(6, dtype=np.float32).reshape(2, 3))
    with pytest.raises(DataFileError, match=r"\(N, >=4\)"):
        npy_points(path, what="scan")
    np.testing.assert_array_equal(npy_points(path, what="scan", min_columns=3)[:, 3], [0.0, 0.0])
    np.save(path, np.array([[0.0, np.inf, 0.0, 0.0]]))
    with pytest.raises(DataFileError, match="NaN or infinite"):
        npy_points(path, what="scan")
    np.save(path, np.array([[1], [2], [3]], dtype=np.uint16))
    np.testing.assert_array_equal(npy_labels(path, 3, what="labels"), [1, 2, 3])
    path.write_bytes(path.read_bytes()[:-2])
    with pytest.raises(DataFileError, match=r"a\.npy cannot be read as a \.npy array"):
        npy_labels(path, 3, what="labels")


def test_select_scenes() -> None:
    splits = {"train": ("00", "01"), "valid": ("08",)}
    assert select_scenes(["00", "08", "09"], "", (), splits, dataset="X", root=Path("/r")) == ["00", "08", "09"]
    assert select_scenes(["00", "08", "09"], "train", (), splits, dataset="X", root=Path("/r")) == ["00"]
    assert select_scenes(["00", "08"], "", ("08",), splits, dataset="X", root=Path("/r")) == ["08"]
    with pytest.raises(ConfigError, match=r"X split 'valid' selects none .* the split's: \['08'\]"):
        select_scenes(["00"], "valid", (), splits, dataset="X", root=Path("/r"))
    with pytest.raises(ConfigError, match=r"unknown X split 'test'; known: \['train', 'valid'\]"):
        select_scenes(["00"], "test", (), splits, dataset="X", root=Path("/r"))


def test_release_choice() -> None:
    assert release_choice(AdapterOptions("d"), ("a", "b"), "X") == "a"  # the pipeline's default version
    assert release_choice(AdapterOptions("d", version=""), ("a", "b"), "X") == "a"
    assert release_choice(AdapterOptions("d", version="b"), ("a", "b"), "X") == "b"
    with pytest.raises(ConfigError, match=r"X has the releases \['a', 'b'\] \(default a\)"):
        release_choice(AdapterOptions("d", version="v1.0-mini"), ("a", "b"), "X")


def test_each_layout_matches_only_its_own_catalog_entry(tiny_world: TinyWorld, rellis3d: SyntheticRellis3d,
                                                        synlidar: SyntheticSynLidar, daps3d: SyntheticDaps3d,
                                                        synth4d: SyntheticSynth4d, tmp_path: Path) -> None:
    """The layout hint is right only if no entry's index files match another dataset's folder."""
    kitti = write_synthetic_kitti(tmp_path, sequences=("00",), scans_per_sequence=1, azimuth_steps=32, beams=32)
    roots = {"nuscenes": (tiny_world.dataroot, tiny_world.version), "semantickitti": (kitti.root, ""),
             "rellis3d": (rellis3d.root, ""), "synlidar": (synlidar.root, ""), "daps3d": (daps3d.root, ""),
             "synth4d": (synth4d.root, "")}
    for owner, (root, version) in roots.items():
        matching = [entry.name for entry in ADAPTERS if index_signature(entry, str(root), version or "v1.0-trainval")]
        assert matching == [owner], f"{owner}'s folder matches the index files of {matching}"
