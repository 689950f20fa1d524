"""The explicit list of prediction formats, and which scans `predict` takes (fast: no model trained)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import pytest

from superflow.schemas import FRAMES, read_table, write_table
from superflow.trainer.cli import main
from superflow.trainer.downstream.scans import Scan, load_scan_index
from superflow.trainer.errors import TrainerError
from superflow.trainer.predict.base import check_original_points
from superflow.trainer.predict.formats import FORMAT_NAMES, FORMATS, prediction_format
from superflow.trainer.predict.run import select_scans
from tests.trainer.downstream.helpers import write_scans_folder


def test_the_command_offers_every_format_of_the_list() -> None:
    option = next(p for p in main.commands["predict"].params if p.name == "format_name")
    assert isinstance(option.type, click.Choice) and tuple(option.type.choices) == FORMAT_NAMES
    assert FORMAT_NAMES == ("nuscenes-lidarseg", "semantickitti") and len(FORMATS) == 2
    with pytest.raises(TrainerError, match="known: nuscenes-lidarseg, semantickitti"):
        prediction_format("waymo")


def test_scans_come_in_time_order_and_quarantined_ones_are_refused(tmp_path: Path) -> None:
    root = write_scans_folder(tmp_path / "scans")
    index = load_scan_index(root)
    assert [r.token for r in select_scans(index, ["scene-0001"])] == [f"scan-01-0{i}" for i in range(3)]
    assert len(select_scans(index, [])) == 6
    with pytest.raises(TrainerError, match="not scenes of"):
        select_scans(index, ["scene-0009"])
    table = read_table(root / FRAMES.path, FRAMES).to_pydict()
    table["status"][4] = "quarantined:unreadable file"  # scene-0001's second scan
    table["shard"][4], table["index_in_shard"][4] = "", -1
    write_table(root / FRAMES.path, FRAMES, table)
    index = load_scan_index(root)
    assert len(select_scans(index, ["scene-0000"])) == 3  # the other scene is still whole
    with pytest.raises(TrainerError, match=r"1 scan\(s\) of these scenes were quarantined.*scan-01-01"):
        select_scans(index, [])


def test_a_stored_scan_must_be_its_files_cloud(tmp_path: Path) -> None:
    xyz = np.arange(12, dtype=np.float32).reshape(4, 3)
    scan = Scan("t", xyz, np.zeros(4, np.float32), np.zeros(4, np.uint8), np.eye(4))
    path = tmp_path / "points.bin"
    np.column_stack([xyz, np.ones(4, np.float32)]).astype(np.float32).tofile(path)
    check_original_points(scan, path, 4)  # the same cloud: accepted
    with pytest.raises(TrainerError, match="stores 4 points, .* holds 3"):
        np.column_stack([xyz[:3], np.ones(3, np.float32)]).astype(np.float32).tofile(path)
        check_original_points(scan, path, 4)
    with pytest.raises(TrainerError, match="not a whole number of 5-float points"):
        check_original_points(scan, path, 5)
    with pytest.raises(TrainerError, match="no such point file"):
        check_original_points(scan, tmp_path / "missing.bin", 4)
