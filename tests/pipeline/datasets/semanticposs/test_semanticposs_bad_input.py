"""Bad SemanticPOSS inputs: a root without tag/ folders is named (and what it looks like instead), a
label id outside the map names its file, a tag that disagrees with its scan and a point file that is
not whole records each cost that one scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, DatasetError
from superflow.pipeline.datasets.catalog import ADAPTERS, adapter_entry, open_adapter
from superflow.pipeline.datasets.semanticposs.adapter import SemanticPossAdapter
from superflow.synth.kitti import write_synthetic_kitti
from superflow.synth.semanticstf import write_synthetic_semanticstf
from tests.pipeline.datasets.engine_checks import assert_only_quarantined, run_pipeline, truncate


def _open(root: Path) -> SemanticPossAdapter:
    return open_adapter(adapter_entry("semanticposs"), str(root), "v1.0-trainval", adapters=ADAPTERS)


def test_a_semantickitti_root_is_named(tmp_path: Path) -> None:
    kitti = write_synthetic_kitti(tmp_path, sequences=("03",), scans_per_sequence=1, azimuth_steps=64, beams=32)
    with pytest.raises(DatasetError) as info:
        _open(kitti.root)
    assert f"{kitti.root / 'sequences' / '03' / 'tag'} is missing" in str(info.value)
    assert "looks like another dataset instead: semantickitti" in str(info.value)


def test_a_semanticstf_root_is_named(tmp_path: Path) -> None:
    stf = write_synthetic_semanticstf(tmp_path, frames_per_split={"val": 1}, azimuth_steps=64)
    with pytest.raises(DatasetError) as info:
        _open(stf.root)
    assert "holds no sequences/ folder" in str(info.value)
    assert "looks like another dataset instead: semanticstf" in str(info.value)


def test_an_id_outside_the_map_names_the_file(poss_copy: Path) -> None:
    path = poss_copy / "sequences" / "03" / "labels" / "000000.label"
    words = np.fromfile(path, dtype="<i4")
    words[:2] = (5 << 16) | 23  # instance 5, semantic 23: not a SemanticPOSS id
    words.tofile(path)
    adapter = SemanticPossAdapter(poss_copy)
    with pytest.raises(DataFileError, match=r"03/labels/000000\.label holds ids \[23\]"):
        adapter.scan(adapter.record("03_000000"))


def test_a_tag_that_disagrees_with_its_scan(poss_copy: Path) -> None:
    adapter = SemanticPossAdapter(poss_copy)
    record = adapter.record("00_000001")
    path = poss_copy / "sequences" / "00" / "tag" / "000001.tag"
    tag = np.fromfile(path, dtype=np.uint8)
    n = int(tag.sum())
    tag[np.flatnonzero(tag)[5]] = 0
    tag.tofile(path)
    with pytest.raises(DataFileError, match=rf"tag/000001\.tag marks {n - 1} cells but its scan has {n} points"):
        adapter.scan(record)
    truncate(path, 7)
    with pytest.raises(DataFileError, match=r"000001\.tag has 71993 bytes, not 40 rows"):
        adapter.scan(record)
    tag[0] = 2
    tag.tofile(path)
    with pytest.raises(DataFileError, match="values other than 0 and 1"):
        adapter.scan(record)
    path.unlink()
    with pytest.raises(DataFileError, match=r"tag file .*000001\.tag cannot be read"):
        adapter.scan(record)


def test_bad_scans_are_quarantined_alone(poss_copy: Path, tmp_path: Path) -> None:
    truncate(poss_copy / "sequences" / "03" / "velodyne" / "000001.bin", 4)  # 3 of 4 floats of the last point
    code, output, rows = run_pipeline("semanticposs", poss_copy, tmp_path / "out")
    assert len(rows) == 4
    assert_only_quarantined(rows, "03_000001", "velodyne/000001.bin", "not a positive multiple of 16")
    (poss_copy / "sequences" / "00" / "tag" / "000000.tag").unlink()
    code, output, rows = run_pipeline("semanticposs", poss_copy, tmp_path / "again")
    assert sorted(r["sample_token"] for r in rows if r["status"] != "ok") == ["00_000000", "03_000001"]
    assert "000000.tag cannot be read" in next(r["status"] for r in rows if r["sample_token"] == "00_000000")
