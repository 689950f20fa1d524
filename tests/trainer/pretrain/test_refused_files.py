"""A file holding Python objects is refused in one line that does not pass on torch's advice to
retry with weights_only=False (that would run code from the file)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
import torch

from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.errors import CheckpointError
from superflow.trainer.pretrain.checkpoint import load_checkpoint
from superflow.trainer.pretrain.export import load_backbone


def _pickled_object_file(path: Path) -> Path:
    torch.save({"format": "superflow.backbone", "payload": argparse.Namespace(x=1)}, path)
    return path


@pytest.mark.parametrize("load", [load_checkpoint, load_backbone, load_segmentation])
def test_a_file_with_python_objects_is_refused_without_torchs_advice(tmp_path: Path, load) -> None:
    path = _pickled_object_file(tmp_path / "model.pt")
    with pytest.raises(CheckpointError) as caught:
        load(path)
    message = str(caught.value)
    assert str(path) in message and "argparse.Namespace" in message and "refused" in message
    assert "weights_only=False" not in message and "weights_only` set to `False`" not in message
    assert "safe_globals" not in message and "\n" not in message and "\x1b" not in message


def test_a_truncated_file_gets_a_short_reason(tmp_path: Path) -> None:
    path = tmp_path / "step.pt"
    path.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(CheckpointError, match=r"step\.pt: not a readable checkpoint \(\w+Error: .*\); delete it"):
        load_checkpoint(path)
