"""The synthetic ScribbleKITTI writer: scribbles beside the dense labels of train sequences only, in
SemanticKITTI's .label format, strokes of the dense ids covering about 8 % of the points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.schemas.errors import ConfigError
from superflow.synth.scribblekitti import SyntheticScribbleKitti, write_synthetic_scribblekitti


def test_scribbles_only_in_train_sequences(synthetic_scribble: SyntheticScribbleKitti) -> None:
    sequences = synthetic_scribble.root / "sequences"
    assert synthetic_scribble.scribbled == ("00",)
    assert sorted(p.name for p in (sequences / "00").iterdir()) == [
        "calib.txt", "labels", "poses.txt", "scribbles", "times.txt", "velodyne"]
    assert sorted(p.name for p in (sequences / "00" / "scribbles").iterdir()) == ["000000.label", "000001.label"]
    assert not (sequences / "08" / "scribbles").exists() and (sequences / "08" / "labels").is_dir()
    assert not (sequences / "11" / "scribbles").exists() and not (sequences / "11" / "labels").exists()


def test_scribble_words_are_strokes_of_the_dense_ids(synthetic_scribble: SyntheticScribbleKitti) -> None:
    folder = synthetic_scribble.root / "sequences" / "00"
    for i in range(2):
        points = np.fromfile(folder / "velodyne" / f"{i:06d}.bin", dtype="<f4")
        scribble = (folder / "scribbles" / f"{i:06d}.label").read_bytes()
        assert len(scribble) == 4 * (points.size // 4)  # one uint32 word per point
        words = np.frombuffer(scribble, dtype="<u4")
        dense = np.fromfile(folder / "labels" / f"{i:06d}.label", dtype="<u4")
        labelled = words != 0
        assert 0.07 <= labelled.mean() <= 0.12  # ScribbleKITTI labels 8.06 % of its points
        np.testing.assert_array_equal(words[labelled], dense[labelled] & 0xFFFF)  # no instance bits
        assert (dense >> 16).any()  # ... which the dense labels do carry
        # Strokes: labelled points come in runs, not scattered one by one.
        starts = np.count_nonzero(np.diff(labelled.astype(np.int8)) == 1)
        assert starts <= labelled.sum() / 10


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_arguments_same_bytes(tmp_path: Path) -> None:
    kwargs = dict(sequences=("03",), scans_per_sequence=1, azimuth_steps=64, seed=4)
    a = write_synthetic_scribblekitti(tmp_path / "a", **kwargs)
    b = write_synthetic_scribblekitti(tmp_path / "b", **kwargs)
    assert _files(a.root) == _files(b.root)
    c = write_synthetic_scribblekitti(tmp_path / "c", **{**kwargs, "scribble_share": 0.5})
    share = np.mean(np.fromfile(c.root / "sequences" / "03" / "scribbles" / "000000.label", dtype="<u4") != 0)
    assert 0.45 <= share <= 0.6


@pytest.mark.parametrize("share", [0.0, 1.5])
def test_bad_share(tmp_path: Path, share: float) -> None:
    with pytest.raises(ConfigError, match="scribble_share"):
        write_synthetic_scribblekitti(tmp_path, scribble_share=share)
