"""Every malformed RELLIS-3D input fails with our error type, naming the file (and the run goes on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import CalibrationError, DataFileError, MissingTableError
from superflow.pipeline.datasets.rellis3d.adapter import Rellis3dAdapter
from superflow.synth.rellis3d import SyntheticRellis3d
from superflow.synth.synlidar import SyntheticSynLidar
from tests.pipeline.datasets.scan_folder_checks import check_truncated_scan_is_quarantined, check_wrong_layout, frames
from tests.pipeline.datasets.scan_folder_checks import run_cli
from tests.pipeline.datasets.scan_folder_fixtures import copy_of

TOKEN = "00000_000101"


def test_wrong_layout_names_the_expected_folder_and_what_it_looks_like(synlidar: SyntheticSynLidar) -> None:
    check_wrong_layout("rellis3d", synlidar.root, "NNNNN/os1_cloud_node_kitti_bin/", "synlidar")


def test_truncated_scan_is_one_quarantined_scan(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    check_truncated_scan_is_quarantined("rellis3d", copy_of(rellis3d.root, tmp_path), tmp_path / "out", TOKEN)


def test_whole_records_that_are_no_whole_grid_columns(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    adapter = Rellis3dAdapter(copy_of(rellis3d.root, tmp_path))
    record = adapter.record(TOKEN)
    record.lidar_path.write_bytes(record.lidar_path.read_bytes()[:-16])  # one point short of 64 x 64
    with pytest.raises(DataFileError, match=r"000101\.bin has 4095 points, not whole columns of 64 rings"):
        adapter.scan(record)


def test_label_id_outside_the_map_names_the_file(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    adapter = Rellis3dAdapter(copy_of(rellis3d.root, tmp_path))
    record = adapter.record(TOKEN)
    raw = np.fromfile(record.lidarseg_path, dtype="<u4")
    raw[7] = 2  # an id of the RELLIS ontology that the LiDAR map does not hold
    raw.tofile(record.lidarseg_path)
    with pytest.raises(DataFileError, match=r"label file .*000101\.label holds ids \[2\]"):
        adapter.scan(record)


def test_labels_of_another_count(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    adapter = Rellis3dAdapter(copy_of(rellis3d.root, tmp_path))
    record = adapter.record(TOKEN)
    record.lidarseg_path.write_bytes(record.lidarseg_path.read_bytes()[:-8])
    with pytest.raises(DataFileError, match=r"000101\.label holds 4094 labels but its scan has 4096 points"):
        adapter.scan(record)


def test_a_short_poses_file_costs_the_scans_it_lacks(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    poses = root / "00000" / "poses.txt"
    poses.write_text("".join(poses.read_text().splitlines(keepends=True)[:102]))  # lines for scans 0..101
    adapter = Rellis3dAdapter(root)
    adapter.record(TOKEN)
    with pytest.raises(CalibrationError, match=r"poses\.txt has 102 poses but scan 000103 needs line 104"):
        adapter.record("00000_000103")
    code, output = run_cli("rellis3d", root, tmp_path / "out")
    assert code == 1, output
    status = {r["sample_token"]: r["status"] for r in frames(tmp_path / "out")}
    assert "needs line 104" in status.pop("00000_000103") and set(status.values()) == {"ok"}


def test_bad_pose_and_calib_lines(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    poses = root / "00000" / "poses.txt"
    lines = poses.read_text().splitlines(keepends=True)
    lines[101] = " ".join(["2"] * 12) + "\n"
    poses.write_text("".join(lines))
    with pytest.raises(CalibrationError, match=r"scan 000101 \(.*poses\.txt line 102\) is not a rigid transform"):
        Rellis3dAdapter(root).record(TOKEN)
    calib = root / "00000" / "calib.txt"
    calib.write_text(calib.read_text().splitlines()[0] + "\n")  # P0 only
    with pytest.raises(CalibrationError, match=r"RELLIS-3D reads calib\.txt's Tr.*has no 'Tr:' line"):
        Rellis3dAdapter(root).record("00000_000100")


def test_split_lists(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    (root / "pt_test.lst").unlink()
    with pytest.raises(MissingTableError, match=r"pt_test\.lst cannot be read.*Ouster LiDAR Split File"):
        Rellis3dAdapter(root, split="test")
    lst = root / "pt_val.lst"
    lst.write_text(lst.read_text() + "00001/vel_cloud_node_kitti_bin/000103.bin\n")
    with pytest.raises(MissingTableError, match=r"pt_val\.lst line 3 is not"):
        Rellis3dAdapter(root, split="valid")
    lst.write_text("00001/os1_cloud_node_kitti_bin/000101.bin 00001/os1_cloud_node_semantickitti_label_id/000103.label\n")
    with pytest.raises(MissingTableError, match=r"pt_val\.lst line 1 is not"):
        Rellis3dAdapter(root, split="valid")
    lst.write_text("00001/os1_cloud_node_kitti_bin/000101.bin\n" * 2)
    with pytest.raises(MissingTableError, match=r"lists 00001/os1_cloud_node_kitti_bin/000101\.bin twice"):
        Rellis3dAdapter(root, split="valid")


def test_a_listed_sequence_not_on_disk_costs_its_scans_only(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    (root / "pt_val.lst").write_text("00001/os1_cloud_node_kitti_bin/000101.bin\n"
                                     "00004/os1_cloud_node_kitti_bin/000007.bin\n")
    adapter = Rellis3dAdapter(root, split="valid")
    assert [s.name for s in adapter.scenes()] == ["00001", "00004"]
    adapter.record("00001_000101")
    with pytest.raises(CalibrationError, match=r"00004/poses\.txt cannot be read.*fully extracted"):
        adapter.record("00004_000007")


def test_two_files_of_one_scan_number(rellis3d: SyntheticRellis3d, tmp_path: Path) -> None:
    root = copy_of(rellis3d.root, tmp_path)
    folder = root / "00000" / "os1_cloud_node_kitti_bin"
    (folder / "101.bin").write_bytes((folder / "000101.bin").read_bytes())
    with pytest.raises(MissingTableError, match=r"000101\.bin and .*101\.bin are both scan 101"):
        Rellis3dAdapter(root)
