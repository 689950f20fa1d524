"""RELLIS-3D, SynLiDAR, DAPS-3D and Synth4D feed the downstream path as they are today: synthetic release ->
scans through the engine -> finetune on half the training scans -> evaluate on a held-out scene -> report
(its Table 3 cell), each with its own learning classes."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from superflow.pipeline.run.scans import write_scans
from superflow.schemas import FRAMES, read_table
from superflow.synth.daps3d import write_synthetic_daps3d
from superflow.synth.rellis3d import write_synthetic_rellis3d
from superflow.synth.synlidar import write_synthetic_synlidar
from superflow.synth.synth4d import write_synthetic_synth4d
from superflow.trainer.cli import main
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY
from tests.trainer.downstream.table3_cell import assert_cell_is_the_evaluation, report_cell

# dataset -> (writer of a tiny release, the held-out scene, the learning classes, the dataset name stored)
DATASETS: dict[str, tuple[Callable[[Path], Any], str, int, str]] = {
    "rellis3d": (lambda out: write_synthetic_rellis3d(out, scan_numbers=(0, 1, 2, 3), columns=64), "00001", 14,
                 "rellis3d"),
    "synlidar": (lambda out: write_synthetic_synlidar(out, sequences=("00", "01"), scans_per_sequence=4, columns=64),
                 "01", 19, "synlidar"),
    "daps3d": (lambda out: write_synthetic_daps3d(out, sequences=("00", "08"), scans_per_sequence=4, columns=64), "08",
               4, "daps3d/daps-1"),
    "synth4d": (lambda out: write_synthetic_synth4d(out, frame_ids=(0, 1, 2, 3), columns=64), "Town10HD", 7,
                "synth4d/kitti_synth"),
}


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("dataset", sorted(DATASETS))
def test_scans_finetune_on_half_and_evaluate(dataset: str, tmp_path: Path) -> None:
    write, val_scene, classes, stored_name = DATASETS[dataset]
    scans = write_scans(dataset, write(tmp_path / "data").root, tmp_path / "scans").out
    run = tmp_path / "ft"
    out = _invoke("finetune", "--data", str(scans), "--out", str(run), "--init", "random", "--fraction", "0.5", *TINY,
                  "optim.epochs=1", f"data.val_scenes=[{val_scene}]", *NO_AUGMENT)
    assert "finetune: 1 steps on 2 scans" in out  # half of the 4 training scans, batches of 2
    out = _invoke("evaluate", "--data", str(scans), "--model", str(run / "model.pt"), "--device", "cpu",
                  "--val-scenes", val_scene)
    assert "4 validation scans" in out and "mIoU without voting" in out
    report = json.loads((run / "eval.json").read_text())
    assert len(report["without_voting"]["iou"]) == classes  # the dataset's classes, read from the scans
    assert 0.0 <= report["without_voting"]["miou"] <= 1.0
    # the stride rule's list, written once beside the data and reused by every run on it, and the run's copy
    assert (scans / "portions" / "half.txt").is_file() and (run / "portion.txt").is_file()
    assert {row["dataset"] for row in read_table(scans / "frames.parquet", FRAMES).to_pylist()} == {stored_name}
    # the Table 3 cell is this evaluation; the family name picks the column ("daps3d/daps-1" -> DAPS-3D)
    column = {"rellis3d": "Rellis-3D", "synlidar": "SynLiDAR", "daps3d": "DAPS-3D", "synth4d": "Synth4D"}[dataset]
    assert_cell_is_the_evaluation(report_cell(run, tmp_path / "report", f"{column} Half"), run,
                                  voted=report.get("with_voting") is not None)
