"""write_png: an inspect mosaic is written whole or not at all."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.tools import visualize
from superflow.pipeline.tools.visualize import write_png


def _image() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (12, 20, 3), dtype=np.uint8)


def test_write_png_writes_the_pixels_under_new_folders(tmp_path: Path) -> None:
    path = write_png(tmp_path / "a" / "b" / "x.png", _image())
    np.testing.assert_array_equal(cv2.imread(str(path)), _image())
    assert sorted(p.name for p in path.parent.iterdir()) == ["x.png"]  # no temporary left


def test_write_png_failures_leave_the_earlier_file_and_name_the_path(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_png(tmp_path / "x.png", _image())
    before = path.read_bytes()
    with pytest.raises(DataFileError, match="cannot encode PNG .*x.png"):
        write_png(path, np.zeros((0, 4, 3), np.uint8))

    def full_disk(final, data):  # type: ignore[no-untyped-def]
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(visualize, "atomic_write_bytes", full_disk)
    with pytest.raises(DataFileError, match="cannot write PNG .*x.png .No space left on device"):
        write_png(path, _image()[::-1].copy())
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["x.png"]
