"""Every malformed SemanticKITTI input fails with our error type, naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.semantickitti.reader import SemanticKittiReader
from superflow.pipeline.base.errors import CalibrationError, DataFileError, DatasetError

SEQ = "00"


def _folder(root: Path) -> Path:
    return root / "sequences" / SEQ


def _first_scan(root: Path) -> tuple[SemanticKittiReader, Path, Path]:
    reader = SemanticKittiReader(root)
    scan = next(reader.scans(SEQ))
    assert scan.label_path is not None
    return reader, scan.velodyne_path, scan.label_path


def test_bin_not_a_multiple_of_16_bytes(kitti_copy: Path) -> None:
    reader, bin_path, _ = _first_scan(kitti_copy)
    bin_path.write_bytes(bin_path.read_bytes()[:-6])
    with pytest.raises(DataFileError, match=r"000000\.bin has \d+ bytes, not a positive multiple of 16"):
        reader.read_scan(bin_path)
    bin_path.write_bytes(b"")
    with pytest.raises(DataFileError, match="empty or truncated"):
        reader.read_scan(bin_path)
    with pytest.raises(DataFileError, match="cannot be read"):
        reader.read_scan(bin_path.with_name("999999.bin"))


def test_bin_with_nan(kitti_copy: Path) -> None:
    reader, bin_path, _ = _first_scan(kitti_copy)
    points = np.fromfile(bin_path, dtype="<f4").reshape(-1, 4)
    points[3, 1] = np.nan
    points.tofile(bin_path)
    with pytest.raises(DataFileError, match=r"000000\.bin holds NaN"):
        reader.read_scan(bin_path)


def test_label_length_mismatch(kitti_copy: Path) -> None:
    reader, bin_path, label_path = _first_scan(kitti_copy)
    n = len(reader.read_scan(bin_path))
    label_path.write_bytes(label_path.read_bytes()[:-4])
    with pytest.raises(DataFileError, match=rf"000000\.label holds {n - 1} labels but its scan has {n} points"):
        reader.read_labels(label_path, n)
    label_path.write_bytes(label_path.read_bytes()[:-1])
    with pytest.raises(DataFileError, match=r"000000\.label has \d+ bytes, not a multiple of 4"):
        reader.read_labels(label_path, n)


def test_unknown_raw_label_ids(kitti_copy: Path) -> None:
    reader, bin_path, label_path = _first_scan(kitti_copy)
    raw = np.fromfile(label_path, dtype="<u4")
    raw[:5] = (7 << 16) | 77  # instance 7, semantic id 77: not a SemanticKITTI class
    raw.tofile(label_path)
    with pytest.raises(DataFileError, match=r"000000\.label holds ids \[77\]"):
        reader.read_labels(label_path, len(raw))


def test_calib_without_tr(kitti_copy: Path) -> None:
    calib = _folder(kitti_copy) / "calib.txt"
    calib.write_text("".join(line + "\n" for line in calib.read_text().splitlines() if not line.startswith("Tr")))
    with pytest.raises(CalibrationError, match=r"calib\.txt has no 'Tr:' line"):
        list(SemanticKittiReader(kitti_copy).scans(SEQ))


def test_calib_blank_lines_are_skipped(kitti_copy: Path, synthetic_kitti) -> None:
    calib = _folder(kitti_copy) / "calib.txt"
    calib.write_text("\n" + calib.read_text().replace("\n", "\n\n") + "\n   \n")
    scans = list(SemanticKittiReader(kitti_copy).scans(SEQ))
    np.testing.assert_allclose(scans[-1].global_from_lidar, synthetic_kitti.lidar_poses[SEQ][-1], atol=1e-9)


def test_calib_malformed_lines(kitti_copy: Path) -> None:
    calib = _folder(kitti_copy) / "calib.txt"
    good = calib.read_text()
    for bad, message in (("Tr: 1 2 3\n", "expected 12 finite numbers, got 3"),
                         ("just some words\n", "is not 'KEY: 12 numbers'"),
                         ("Tr: " + " ".join(["x"] * 12) + "\n", "expected 12 numbers"),
                         ("Tr: " + " ".join(["2"] * 12) + "\n", "Tr's rotation block is not a rotation")):
        lines = [line for line in good.splitlines(keepends=True) if not line.startswith("Tr")]
        calib.write_text("".join(lines) + bad)
        with pytest.raises(CalibrationError, match=message) as info:
            list(SemanticKittiReader(kitti_copy).scans(SEQ))
        assert "calib.txt" in str(info.value)


def test_poses_with_fewer_lines_than_scans(kitti_copy: Path) -> None:
    poses = _folder(kitti_copy) / "poses.txt"
    poses.write_text(poses.read_text().splitlines()[0] + "\n")
    with pytest.raises(CalibrationError, match=r"poses\.txt has 1 poses but .* holds scans up to 000001"):
        list(SemanticKittiReader(kitti_copy).scans(SEQ))


def test_poses_with_a_blank_line_inside(kitti_copy: Path) -> None:
    poses = _folder(kitti_copy) / "poses.txt"
    lines = poses.read_text().splitlines()
    poses.write_text(lines[0] + "\n\n" + "\n".join(lines[1:]) + "\n")
    with pytest.raises(CalibrationError, match=r"poses\.txt line 2 is blank"):
        list(SemanticKittiReader(kitti_copy).scans(SEQ))


def test_times_with_fewer_lines_than_scans(kitti_copy: Path) -> None:
    times = _folder(kitti_copy) / "times.txt"
    times.write_text(times.read_text().splitlines()[0] + "\n")
    with pytest.raises(DataFileError, match=r"times\.txt has 1 lines"):
        list(SemanticKittiReader(kitti_copy).scans(SEQ))


def test_missing_label_file_in_a_labelled_sequence(kitti_copy: Path) -> None:
    (_folder(kitti_copy) / "labels" / "000001.label").unlink()
    with pytest.raises(DataFileError, match=r"000001\.label is missing"):
        list(SemanticKittiReader(kitti_copy).scans(SEQ))


def test_missing_files_and_folders(kitti_copy: Path, tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="holds no sequences/ folder"):
        SemanticKittiReader(tmp_path / "nowhere")
    reader = SemanticKittiReader(kitti_copy)
    with pytest.raises(DatasetError, match=r"sequence '05' is not a folder .* present: \['00', '08', '11'\]"):
        list(reader.scans("05"))
    (_folder(kitti_copy) / "poses.txt").unlink()
    with pytest.raises(CalibrationError, match=r"poses\.txt cannot be read"):
        list(reader.scans(SEQ))
