"""Bad SemanticSTF inputs: a root without split folders is named (and what it looks like instead), a
value outside the map (the upper bits are not masked) names its file, a 4-float file or a truncated one
is not whole 20-byte records and costs that one scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, DatasetError
from superflow.pipeline.datasets.catalog import ADAPTERS, adapter_entry, open_adapter
from superflow.pipeline.datasets.semanticstf.adapter import SemanticStfAdapter
from superflow.synth.semanticposs import write_synthetic_semanticposs
from tests.pipeline.datasets.engine_checks import assert_only_quarantined, run_pipeline, truncate


def test_a_semanticposs_root_is_named(tmp_path: Path) -> None:
    poss = write_synthetic_semanticposs(tmp_path, sequences=("00",), scans_per_sequence=1, columns=64)
    with pytest.raises(DatasetError) as info:
        open_adapter(adapter_entry("semanticstf"), str(poss.root), "v1.0-trainval", adapters=ADAPTERS)
    message = str(info.value)
    assert "holds none of SemanticSTF's split folders train/velodyne/, val/velodyne/, test/velodyne/" in message
    assert "looks like another dataset instead:" in message and "semanticposs (SemanticPOSS" in message


def test_a_label_value_outside_the_map_names_the_file(stf_copy: Path) -> None:
    path = stf_copy / "val" / "labels" / "000000.label"
    labels = np.fromfile(path, dtype="<i4")
    labels[0] = (1 << 16) | 9  # would be road with a 16-bit mask; SemanticSTF's value is the whole int32
    labels[1] = 21
    labels.tofile(path)
    adapter = SemanticStfAdapter(stf_copy)
    with pytest.raises(DataFileError, match=r"val/labels/000000\.label holds ids \[21, 65545\]"):
        adapter.scan(adapter.record("val_000000"))


def test_four_floats_a_point_is_not_semanticstf(stf_copy: Path) -> None:
    path = stf_copy / "train" / "velodyne" / "000000.bin"
    points = np.fromfile(path, dtype="<f4").reshape(-1, 5)[:5]
    points[:, :4].copy().tofile(path)  # 5 points of 16 bytes = 80 bytes: 4 records of 20, so the count is wrong
    adapter = SemanticStfAdapter(stf_copy)
    with pytest.raises(DataFileError, match=r"labels/000000\.label is \d+ bytes, more than it can hold .*its 4-point scan"):
        adapter.scan(adapter.record("train_000000"))
    points[:4, :4].copy().tofile(path)  # 64 bytes: not whole 20-byte records
    with pytest.raises(DataFileError, match=r"000000\.bin has 64 bytes, not a positive multiple of 20"):
        adapter.scan(adapter.record("train_000000"))


def test_bad_scans_are_quarantined_alone(stf_copy: Path, tmp_path: Path) -> None:
    truncate(stf_copy / "val" / "velodyne" / "000001.bin", 4)  # the fifth float of the last point gone
    (stf_copy / "train" / "labels" / "000001.label").unlink()
    code, output, rows = run_pipeline("semanticstf", stf_copy, tmp_path / "out")
    assert len(rows) == 5
    bad = {r["sample_token"]: r["status"] for r in rows if r["status"] != "ok"}
    assert sorted(bad) == ["train_000001", "val_000001"]
    assert "val/velodyne/000001.bin" in bad["val_000001"] and "not a positive multiple of 20" in bad["val_000001"]
    assert "train/labels/000001.label cannot be read" in bad["train_000001"]
    assert_only_quarantined([r for r in rows if r["sample_token"] != "train_000001"], "val_000001")
