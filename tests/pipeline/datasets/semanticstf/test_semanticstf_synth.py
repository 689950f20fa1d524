"""The synthetic SemanticSTF writer: split folders, five float32 a point, whole int32 labels 0..20 with
"invalid" weather clutter, val.txt with each frame's weather; seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.schemas.errors import ConfigError
from superflow.synth.semanticstf import SyntheticStf, write_synthetic_semanticstf


def test_layout_and_val_txt(synthetic_stf: SyntheticStf) -> None:
    root = synthetic_stf.root
    assert root.name == "SemanticSTF" and synthetic_stf.frames == {
        "train": ("000000", "000001"), "val": ("000000", "000001"), "test": ("000000",)}
    for split, names in synthetic_stf.frames.items():
        assert sorted(p.name for p in (root / split / "velodyne").iterdir()) == [f"{n}.bin" for n in names]
        assert sorted(p.name for p in (root / split / "labels").iterdir()) == [f"{n}.label" for n in names]
    lines = (root / "val" / "val.txt").read_text().splitlines()
    assert lines == [f"{n},{synthetic_stf.weather[n]}" for n in ("000000", "000001")]
    assert set(synthetic_stf.weather.values()) <= {"dense_fog", "light_fog", "snow", "rain"}


def test_five_floats_a_point_and_whole_labels(synthetic_stf: SyntheticStf) -> None:
    raw = (synthetic_stf.root / "val" / "velodyne" / "000001.bin").read_bytes()
    labels = np.fromfile(synthetic_stf.root / "val" / "labels" / "000001.label", dtype="<i4")
    assert len(raw) == 20 * len(labels)  # 5 float32 per point, one int32 label per point
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, 5)
    assert not np.allclose(points[:, 4], points[:, 3])  # the fifth value is not the intensity again
    assert points[:, 4].min() >= 0 and points[:, 4].max() <= 63 and np.all(points[:, 4] == np.round(points[:, 4]))
    assert points[:, 3].max() > 1.0  # intensity on the 0..255 scale
    assert labels.min() >= 0 and labels.max() == 20  # whole values 0..20, no instance bits
    invalid = labels == 20
    assert 0.02 <= invalid.mean() <= 0.04  # the weather clutter
    assert np.hypot(points[invalid, 0], points[invalid, 1]).max() <= 8.0
    assert not np.all(np.diff(np.flatnonzero(invalid)) == 1)  # mixed in, not appended


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_arguments_same_bytes(tmp_path: Path) -> None:
    kwargs = dict(frames_per_split={"train": 1, "val": 1}, azimuth_steps=64, seed=2)
    a = write_synthetic_semanticstf(tmp_path / "a", **kwargs)
    b = write_synthetic_semanticstf(tmp_path / "b", **kwargs)
    assert _files(a.root) == _files(b.root)
    assert not (a.root / "test").exists()


@pytest.mark.parametrize("kwargs", [{"frames_per_split": {"valid": 1}}, {"frames_per_split": {"val": -1}},
                                    {"azimuth_steps": 4}])
def test_bad_arguments(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(ConfigError, match="synthetic SemanticSTF"):
        write_synthetic_semanticstf(tmp_path, **kwargs)
