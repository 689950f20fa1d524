"""ScribbleKITTI through the one engine: `superflow-pipeline run --dataset scribblekitti` writes the scans
layout with the adapter's points and labels (scribbles for train), the official split selectable."""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.datasets.scribblekitti.adapter import ScribbleKittiAdapter
from superflow.synth.scribblekitti import SyntheticScribbleKitti
from tests.pipeline.datasets.engine_checks import assert_run_equals_adapter, run_pipeline


def test_run_writes_the_scans_layout(synthetic_scribble: SyntheticScribbleKitti, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, output, rows = run_pipeline("scribblekitti", synthetic_scribble.root, out)
    assert code == 0, output
    assert_run_equals_adapter(out, rows, ScribbleKittiAdapter(synthetic_scribble.root))
    assert (out / "scans").is_dir() and {r["scene_name"] for r in rows} == {"00", "08", "11"}


def test_run_one_split(synthetic_scribble: SyntheticScribbleKitti, tmp_path: Path) -> None:
    code, output, rows = run_pipeline("scribblekitti", synthetic_scribble.root, tmp_path / "out", "dataset.split=train")
    assert code == 0, output
    assert [r["sample_token"] for r in rows] == ["00_000000", "00_000001"]
