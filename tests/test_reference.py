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


def test_every_key_has_a_meaning_from_its_dataclass_docstring() -> None:
    from superflow.reference import SECTIONS, key_meanings
    from superflow.schemas.config import config_reference

    for command, _, cfg in SECTIONS:
        meanings = key_meanings(cfg)
        missing = [key for key, _, _ in config_reference(cfg) if not meanings.get(key)]
        assert not missing, f"{command}: describe {missing} in the Attributes: section of the declaring dataclass"


def test_meanings_come_from_the_declaring_class_and_its_bases() -> None:
    from superflow.reference import attribute_docs, key_meanings
    from superflow.trainer.downstream.config import DownstreamConfig
    from superflow.trainer.settings import BackboneConfig, LossConfig

    loss = attribute_docs(LossConfig)
    assert loss["itl_weight"] == loss["ctl_weight"] == "the term's factor in the total loss."
    assert loss["temperature"].startswith("tau of every contrastive term")
    assert key_meanings(DownstreamConfig())["model.width_scale"] == attribute_docs(BackboneConfig)["width_scale"]
    assert "smaller values give tiny networks" in attribute_docs(BackboneConfig)["width_scale"]  # a continuation line
