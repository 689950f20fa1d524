"""Only regular files are read, each capped by what its format can hold (issue 20.4): a FIFO, a device or
a folder in a data file's place is one DataFileError naming it, at once, never a hang or an endless read."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.datasets.files import image_file_cap, read_float_records, read_regular
from superflow.pipeline.datasets.nuscenes.io import read_image, read_lidarseg
from superflow.pipeline.datasets.rellis3d.index import read_split_list
from superflow.pipeline.datasets.scan_folders import npy_labels, npy_points
from superflow.pipeline.datasets.semantickitti.io import read_calibration, read_raw_labels
from superflow.pipeline.datasets.semanticposs.adapter import read_tag
from superflow.pipeline.datasets.synth4d.splits import read_split


@pytest.fixture(autouse=True)
def no_hang() -> Iterator[None]:
    """A read that blocks (the bug) fails the test after 10 s instead of hanging the suite."""
    def hung(signum: int, frame: object) -> None:
        raise TimeoutError("the read blocked")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(10)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def dev_zero(path: Path) -> Path:
    path.symlink_to("/dev/zero")
    return path


def folder(path: Path) -> Path:
    path.mkdir()
    return path


@pytest.mark.parametrize("make, kind", [(fifo, r"a FIFO \(named pipe\)"), (dev_zero, "a character device"), (folder, "a folder")])
@pytest.mark.parametrize("reader", ["points", "lidarseg", "image", "kitti labels", "kitti calibration", "npy points",
                                    "npy labels", "semanticposs tag", "rellis3d split list", "synth4d split"])
def test_a_special_file_is_refused_at_once(tmp_path: Path, make, kind: str, reader: str) -> None:
    path = make(tmp_path / "file")
    read = {"points": lambda: read_float_records(path, 5, what="LiDAR file"),
            "lidarseg": lambda: read_lidarseg(path, 10),
            "image": lambda: read_image(path, width=64, height=48),
            "kitti labels": lambda: read_raw_labels(path, 10),
            "kitti calibration": lambda: read_calibration(path),
            "npy points": lambda: npy_points(path, what="Synth4D scan"),  # and DAPS-3D's clouds
            "npy labels": lambda: npy_labels(path, 10, what="Synth4D labels"),
            "semanticposs tag": lambda: read_tag(path, 10),
            "rellis3d split list": lambda: read_split_list(path),  # dataset-level files: the whole run would hang
            "synth4d split": lambda: read_split(path)}[reader]
    with pytest.raises(Exception, match=rf"{path} is {kind}, not a regular file") as caught:
        read()
    assert "\n" not in str(caught.value)


def test_a_file_larger_than_its_format_holds_is_refused_unread(tmp_path: Path) -> None:
    labels = tmp_path / "seg.bin"
    labels.write_bytes(bytes(11))
    with pytest.raises(DataFileError, match=r"11 bytes, more than it can hold \(10 bytes: one uint8 label per point"):
        read_lidarseg(labels, 10)
    image = tmp_path / "big.jpg"
    with image.open("wb") as handle:  # sparse: no disk used
        handle.truncate(image_file_cap(64, 48) + 1)
    with pytest.raises(DataFileError, match=r"more than it can hold"):
        read_image(image, width=64, height=48)
    assert image_file_cap(1600, 900) == 4 * 3 * 1600 * 900 + (1 << 20)
    npy = tmp_path / "labels.npy"
    np.save(npy, np.zeros(10_000, dtype=np.int64))  # a label file of another, larger scan
    with pytest.raises(DataFileError, match=r"more than it can hold \(\d+ bytes: one 8-byte label per point of its "
                                            r"10-point scan"):
        npy_labels(npy, 10, what="Synth4D labels")


def test_regular_files_read_as_before(tmp_path: Path) -> None:
    points = np.arange(20, dtype="<f4").reshape(4, 5)
    path = tmp_path / "p.bin"
    points.tofile(path)
    got = read_float_records(path, 5, what="LiDAR file")
    np.testing.assert_array_equal(got, points)
    got[0, 0] = 7.0  # writable, as np.fromfile's arrays were
    link = tmp_path / "link.bin"
    link.symlink_to(path)  # a link to a regular file is followed (real installs link samples/ elsewhere)
    assert read_regular(link, max_bytes=80, what="x").tobytes() == path.read_bytes()
    with pytest.raises(DataFileError, match="cannot be read"):
        read_regular(tmp_path / "absent", max_bytes=1, what="x")
    npy = tmp_path / "p.npy"
    np.save(npy, points)
    np.testing.assert_array_equal(npy_points(npy, what="scan")[:, :4], points[:, :4])
    np.save(npy, np.arange(4, dtype=np.uint32))
    np.testing.assert_array_equal(npy_labels(npy, 4, what="labels"), [0, 1, 2, 3])
    tag = tmp_path / "000000.tag"
    cells = np.zeros(40 * 3, dtype=np.uint8)
    cells[[0, 5, 7]] = 1
    cells.tofile(tag)
    np.testing.assert_array_equal(read_tag(tag, 3), [0, 1, 2])  # row of each point: cells are row-major, 3 a row
