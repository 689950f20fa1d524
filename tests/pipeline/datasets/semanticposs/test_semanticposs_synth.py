"""The synthetic SemanticPOSS writer: the files are what the annotation pipeline's format says (float32 x4
with 0..255 intensity, int32 labels with instance bits, a 40 x 1800 byte tag whose 1-cells are the points
in row-major order, top beam first), seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.schemas.errors import ConfigError
from superflow.synth.semanticposs import SyntheticPoss, write_synthetic_semanticposs


def _scan(root: Path, sequence: str, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    folder = root / "sequences" / sequence
    points = np.fromfile(folder / "velodyne" / f"{i:06d}.bin", dtype="<f4").reshape(-1, 4)
    return points, np.fromfile(folder / "labels" / f"{i:06d}.label", dtype="<i4"), \
        np.fromfile(folder / "tag" / f"{i:06d}.tag", dtype=np.uint8)


def test_layout(synthetic_poss: SyntheticPoss) -> None:
    for sequence in ("00", "03"):
        folder = synthetic_poss.root / "sequences" / sequence
        assert sorted(p.name for p in folder.iterdir()) == ["calib.txt", "labels", "poses.txt", "tag", "velodyne"]
        for sub, suffix in (("velodyne", "bin"), ("labels", "label"), ("tag", "tag")):
            assert sorted(p.name for p in (folder / sub).iterdir()) == [f"00000{i}.{suffix}" for i in range(2)]
        assert len((folder / "poses.txt").read_text().splitlines()) == 2


def test_tag_marks_the_points_in_row_major_order_top_beam_first(synthetic_poss: SyntheticPoss) -> None:
    points, labels, tag = _scan(synthetic_poss.root, "00", 0)
    assert tag.size == 40 * 1800 and set(np.unique(tag).tolist()) == {0, 1}
    assert int(tag.sum()) == len(points) == len(labels)
    cells = np.flatnonzero(tag)
    rows, columns = cells // 1800, cells % 1800
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    per_row = np.array([np.median(elevation[rows == r]) for r in np.unique(rows)])
    assert np.all(np.diff(per_row) < 0)  # row 0 is the top beam
    azimuth = np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360.0
    np.testing.assert_allclose(azimuth, columns * 0.2, atol=0.01)  # column j at azimuth 0.2 j degrees
    assert (np.diff(cells) > 0).all()


def test_intensity_bytes_and_label_words(synthetic_poss: SyntheticPoss) -> None:
    points, labels, _ = _scan(synthetic_poss.root, "03", 1)
    intensity = points[:, 3]
    assert intensity.min() >= 1 and intensity.max() <= 255 and np.all(intensity == np.round(intensity))
    semantic, instance = labels & 0xFFFF, labels >> 16
    assert set(np.unique(semantic).tolist()) <= {0, 1, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20,
                                                  21, 22}
    assert {0, 1, 18, 19, 20} <= set(np.unique(semantic).tolist())  # unlabelled and "not know" points
    things = np.isin(semantic, [4, 5, 6, 7, 21])
    assert (instance[things] > 0).all() and (instance[~things] == 0).all()


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_arguments_same_bytes(tmp_path: Path) -> None:
    a = write_synthetic_semanticposs(tmp_path / "a", sequences=("05",), scans_per_sequence=1, columns=90, seed=3)
    b = write_synthetic_semanticposs(tmp_path / "b", sequences=("05",), scans_per_sequence=1, columns=90, seed=3)
    assert _files(a.root) == _files(b.root)
    assert (a.root / "sequences" / "05" / "tag" / "000000.tag").stat().st_size == 40 * 90


@pytest.mark.parametrize("kwargs", [{"sequences": ("3",)}, {"sequences": ()}, {"scans_per_sequence": 0},
                                    {"columns": 8}])
def test_bad_arguments(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(ConfigError, match="synthetic SemanticPOSS"):
        write_synthetic_semanticposs(tmp_path, **kwargs)
