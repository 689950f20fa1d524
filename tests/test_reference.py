"""The committed config reference must be what the code generates."""

from __future__ import annotations

from pathlib import Path

from superflow.reference import render

DOC = Path(__file__).resolve().parents[1] / "docs" / "CONFIG.md"


def test_config_reference_is_up_to_date() -> None:
    assert DOC.read_text() == render(), "docs/CONFIG.md is stale: run `python -m superflow.reference > docs/CONFIG.md`"


def test_reference_lists_nested_and_optional_keys() -> None:
    text = render()
    for key in ("`superpixels.slic_fast.slic.n_segments`", "`superpixels.onnx.model_path`", "`loss.itl`", "`optim.lr`"):
        assert key in text
