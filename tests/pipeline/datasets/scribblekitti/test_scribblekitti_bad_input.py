"""Bad ScribbleKITTI inputs: a SemanticKITTI root without scribbles is named as such, an id outside the
learning map names its scribble file, and a velodyne file that is not whole records costs that one scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, DatasetError
from superflow.pipeline.datasets.catalog import ADAPTERS, adapter_entry, open_adapter
from superflow.pipeline.datasets.scribblekitti.adapter import ScribbleKittiAdapter
from superflow.synth.kitti import SyntheticKitti
from tests.pipeline.datasets.engine_checks import assert_only_quarantined, run_pipeline, truncate


def test_a_semantickitti_root_without_scribbles_is_named(plain_kitti: SyntheticKitti) -> None:
    with pytest.raises(DatasetError) as info:
        open_adapter(adapter_entry("scribblekitti"), str(plain_kitti.root), "", adapters=ADAPTERS)
    message = str(info.value)
    assert f"{plain_kitti.root / 'sequences' / '00' / 'scribbles'} is missing" in message
    assert "looks like another dataset instead: semantickitti" in message and "pass --dataset semantickitti" in message


def test_a_folder_without_sequences(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"holds no sequences/ folder \(nor dataset/sequences/\); pass the folder "
                                           "the ScribbleKITTI archives extract into"):
        ScribbleKittiAdapter(tmp_path)


def test_an_id_outside_the_map_names_the_scribble_file(scribble_copy: Path) -> None:
    path = scribble_copy / "sequences" / "00" / "scribbles" / "000001.label"
    words = np.fromfile(path, dtype="<u4")
    words[3] = 77  # not a SemanticKITTI id
    words.tofile(path)
    adapter = ScribbleKittiAdapter(scribble_copy)
    with pytest.raises(DataFileError, match=r"scribbles/000001\.label holds ids \[77\]"):
        adapter.scan(adapter.record("00_000001"))


def test_a_missing_scribble_file(scribble_copy: Path) -> None:
    (scribble_copy / "sequences" / "00" / "scribbles" / "000001.label").unlink()
    with pytest.raises(DataFileError, match=r"scribbles/000001\.label is missing although .*scribbles exists"):
        ScribbleKittiAdapter(scribble_copy)


def test_a_scan_of_partial_records_is_quarantined_alone(scribble_copy: Path, tmp_path: Path) -> None:
    path = scribble_copy / "sequences" / "08" / "velodyne" / "000000.bin"
    truncate(path, 6)
    adapter = ScribbleKittiAdapter(scribble_copy)
    with pytest.raises(DataFileError, match=r"000000\.bin has \d+ bytes, not a positive multiple of 16"):
        adapter.scan(adapter.record("08_000000"))
    code, output, rows = run_pipeline("scribblekitti", scribble_copy, tmp_path / "out")
    assert len(rows) == 6
    assert_only_quarantined(rows, "08_000000", "velodyne/000000.bin", "not a positive multiple of 16")
