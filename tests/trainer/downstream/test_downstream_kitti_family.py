"""ScribbleKITTI, SemanticPOSS and SemanticSTF feed the downstream path end to end: the synthetic writer ->
`superflow-pipeline run` (scans layout) -> `superflow-train finetune --fraction half` -> `evaluate` ->
`report` (its Table 3 cell), with each dataset's own classes. POSS and STF have no poses: evaluate is
asked to vote and scores without voting, saying why, and the table shows n/a."""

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
from tests.trainer.downstream.table3_cell import assert_cell_is_the_evaluation, report_cell


def _scribble(root: Path) -> Path:
    return write_synthetic_scribblekitti(root, sequences=("00", "08"), scans_per_sequence=4, azimuth_steps=180).root


def _poss(root: Path) -> Path:
    return write_synthetic_semanticposs(root, sequences=("00", "03"), scans_per_sequence=4, columns=360).root


def _stf(root: Path) -> Path:
    return write_synthetic_semanticstf(root, frames_per_split={"train": 4, "val": 2}, azimuth_steps=180).root


# dataset, writer, validation scene, classes, scans of the validation scene, whether it has poses to vote with,
# its Table 3 column at half the training scans
CASES: dict[str, tuple[Callable[[Path], Path], str, int, int, bool, str]] = {
    "scribblekitti": (_scribble, "08", 19, 4, True, "ScriKITTI Half"),
    "semanticposs": (_poss, "03", 13, 4, False, "SemPOSS Half"),
    "semanticstf": (_stf, "val", 19, 2, False, "SemSTF Half"),
}


@pytest.mark.parametrize("dataset", sorted(CASES))
def test_finetune_half_then_evaluate(dataset: str, tmp_path: Path) -> None:
    write, val_scene, classes, val_scans, has_poses, column = CASES[dataset]
    scans = tmp_path / "scans"
    code, output, rows = run_pipeline(dataset, write(tmp_path / "data"), scans)
    assert code == 0 and all(r["status"] == "ok" for r in rows), output
    run = tmp_path / "run"
    result = CliRunner().invoke(main, ["finetune", "--data", str(scans), "--out", str(run), "--init", "random",
                                       "--fraction", "half", *TINY, "optim.epochs=1", f"data.val_scenes=[{val_scene}]",
                                       *NO_AUGMENT])
    assert result.exit_code == 0, result.output
    record = torch.load(run / "model.pt", weights_only=True)
    assert record["data"]["dataset"] == dataset and record["data"]["fraction"] == 0.5
    assert (record["data"]["num_train_scans"], record["data"]["num_val_scans"]) == (2, val_scans)  # half of 4
    assert len(record["class_names"]) == classes
    args = ["evaluate", "--data", str(scans), "--model", str(run / "model.pt"), "--device", "cpu",
            "--val-scenes", val_scene]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    report = json.loads((run / "eval.json").read_text())
    assert len(report["without_voting"]["iou"]) == classes
    assert 0.0 <= report["without_voting"]["miou"] <= 1.0
    assert (report.get("with_voting") is not None) == has_poses, sorted(report)
    assert ("cannot vote" in result.output) == (not has_poses), result.output
    assert_cell_is_the_evaluation(report_cell(run, tmp_path / "report", column), run, voted=has_poses)
