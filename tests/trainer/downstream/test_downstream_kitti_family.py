"""ScribbleKITTI, SemanticPOSS and SemanticSTF feed the downstream path end to end: the synthetic writer ->
`superflow-pipeline run` (scans layout) -> `superflow-train finetune --fraction 0.5` -> `evaluate`,
with each dataset's own classes. (The Table 3 portions, voting refusal and report are issue 18's trainer
side; this is what exists today.) POSS and STF have no poses, so they are evaluated without voting."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from superflow.synth.scribblekitti import write_synthetic_scribblekitti
from superflow.synth.semanticposs import write_synthetic_semanticposs
from superflow.synth.semanticstf import write_synthetic_semanticstf
from superflow.trainer.cli import main
from tests.pipeline.datasets.engine_checks import run_pipeline
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY


def _scribble(root: Path) -> Path:
    return write_synthetic_scribblekitti(root, sequences=("00", "08"), scans_per_sequence=4, azimuth_steps=180).root


def _poss(root: Path) -> Path:
    return write_synthetic_semanticposs(root, sequences=("00", "03"), scans_per_sequence=4, columns=360).root


def _stf(root: Path) -> Path:
    return write_synthetic_semanticstf(root, frames_per_split={"train": 4, "val": 2}, azimuth_steps=180).root


# dataset, writer, validation scene, classes, scans of the validation scene, whether it has poses to vote with
CASES: dict[str, tuple[Callable[[Path], Path], str, int, int, bool]] = {
    "scribblekitti": (_scribble, "08", 19, 4, True),
    "semanticposs": (_poss, "03", 13, 4, False),
    "semanticstf": (_stf, "val", 19, 2, False),
}


@pytest.mark.parametrize("dataset", sorted(CASES))
def test_finetune_half_then_evaluate(dataset: str, tmp_path: Path) -> None:
    write, val_scene, classes, val_scans, has_poses = CASES[dataset]
    scans = tmp_path / "scans"
    code, output, rows = run_pipeline(dataset, write(tmp_path / "data"), scans)
    assert code == 0 and all(r["status"] == "ok" for r in rows), output
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["finetune", "--data", str(scans), "--out", str(run), "--init", "random",
                                       "--fraction", "0.5", *TINY, "optim.epochs=1", f"data.val_scenes=[{val_scene}]",
                                       *NO_AUGMENT])
    assert result.exit_code == 0, result.output
    record = torch.load(run / "model.pt", weights_only=True)
    assert record["data"]["dataset"] == dataset and record["data"]["fraction"] == 0.5
    assert (record["data"]["num_train_scans"], record["data"]["num_val_scans"]) == (2, val_scans)  # half of 4
    assert len(record["class_names"]) == classes
    args = ["evaluate", "--data", str(scans), "--model", str(run / "model.pt"), "--device", "cpu",
            "--val-scenes", val_scene, *([] if has_poses else ["--no-voting"])]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    report = json.loads((run / "eval.json").read_text())
    assert len(report["without_voting"]["iou"]) == classes
    assert 0.0 <= report["without_voting"]["miou"] <= 1.0
    assert (report.get("with_voting") is not None) == has_poses, sorted(report)
