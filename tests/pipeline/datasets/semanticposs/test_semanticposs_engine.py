"""SemanticPOSS through the one engine: `superflow-pipeline run --dataset semanticposs` writes the scans
layout with the adapter's points, labels and tag rings."""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.datasets.semanticposs.adapter import SemanticPossAdapter
from superflow.synth.semanticposs import SyntheticPoss
from tests.pipeline.datasets.engine_checks import assert_run_equals_adapter, run_pipeline, stored_scan


def test_run_writes_the_scans_layout(synthetic_poss: SyntheticPoss, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, output, rows = run_pipeline("semanticposs", synthetic_poss.root, out)
    assert code == 0, output
    assert_run_equals_adapter(out, rows, SemanticPossAdapter(synthetic_poss.root))
    assert stored_scan(out, rows[0])["ring"].max() == 39
    code, output, rows = run_pipeline("semanticposs", synthetic_poss.root, tmp_path / "val", "dataset.split=valid")
    assert code == 0, output
    assert [r["sample_token"] for r in rows] == ["03_000000", "03_000001"]
