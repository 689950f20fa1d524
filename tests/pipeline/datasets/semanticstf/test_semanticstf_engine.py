"""SemanticSTF through the one engine: `superflow-pipeline run --dataset semanticstf` writes the scans
layout, one scene per split folder."""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.datasets.semanticstf.adapter import SemanticStfAdapter
from superflow.synth.semanticstf import SyntheticStf
from tests.pipeline.datasets.engine_checks import assert_run_equals_adapter, run_pipeline


def test_run_writes_the_scans_layout(synthetic_stf: SyntheticStf, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, output, rows = run_pipeline("semanticstf", synthetic_stf.root, out)
    assert code == 0, output
    assert_run_equals_adapter(out, rows, SemanticStfAdapter(synthetic_stf.root))
    assert [r["scene_name"] for r in rows] == ["test", "train", "train", "val", "val"]
    code, output, rows = run_pipeline("semanticstf", synthetic_stf.root.parent, tmp_path / "val", "dataset.split=val")
    assert code == 0, output
    assert [r["sample_token"] for r in rows] == ["val_000000", "val_000001"]
