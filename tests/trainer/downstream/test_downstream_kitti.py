"""SemanticKITTI feeds the same downstream path: synthetic KITTI -> scans folder -> probe -> evaluate."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from superflow.pipeline.run.scans import write_scans
from superflow.synth.kitti import write_synthetic_kitti
from superflow.trainer.cli import main
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY


def test_semantickitti_scans_train_and_evaluate_with_19_classes(tmp_path: Path) -> None:
    kitti = write_synthetic_kitti(tmp_path / "kitti", sequences=("00", "08"), scans_per_sequence=3, azimuth_steps=180)
    scans = write_scans("semantickitti", kitti.root, tmp_path / "scans").out
    run = tmp_path / "lp"
    args = ["linear-probe", "--data", str(scans), "--out", str(run), "--init", "random", *TINY,
            "optim.epochs=1", "data.val_scenes=[08]", *NO_AUGMENT]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    result = CliRunner().invoke(main, ["evaluate", "--data", str(scans), "--model", str(run / "model.pt"),
                                       "--device", "cpu", "--val-scenes", "08"])
    assert result.exit_code == 0, result.output
    report = json.loads((run / "eval.json").read_text())
    per_class = report["without_voting"]["iou"]
    assert len(per_class) == 19  # the SemanticKITTI learning classes, read from the scans' attributes
    assert 0.0 <= report["without_voting"]["miou"] <= 1.0
