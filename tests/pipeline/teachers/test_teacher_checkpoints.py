"""Strict checkpoint loading: wrappers and prefixes accepted, any key or shape mismatch refused."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tests.pipeline.teachers.teacher_helpers import randomise
from torch import nn

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights, read_checkpoint
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.schemas.errors import ConfigError


class Tiny(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 4, 1)
        self.norm = nn.BatchNorm2d(4)


def _saved(tmp_path: Path, obj: object, name: str = "ckpt.pth") -> Path:
    path = tmp_path / name
    torch.save(obj, path)
    return path


@pytest.mark.parametrize(
    "wrap",
    [
        lambda sd: sd,
        lambda sd: {"model": sd},
        lambda sd: {"state_dict": {f"module.{k}": v for k, v in sd.items()}},
        lambda sd: {"teacher": {**{f"backbone.{k}": v for k, v in sd.items()}, "dino_head.w": torch.zeros(2)}},
        lambda sd: {"student": {}, "teacher": {f"module.backbone.{k}": v for k, v in sd.items()}},
    ],
    ids=["bare", "model", "state_dict+module", "teacher+backbone", "dino-student-teacher"],
)
def test_common_wrappers_load(tmp_path: Path, wrap) -> None:  # type: ignore[no-untyped-def]
    source = randomise(Tiny(), seed=21)
    target = Tiny()
    load_teacher_weights(target, _saved(tmp_path, wrap(source.state_dict())))
    for key, value in source.state_dict().items():
        torch.testing.assert_close(target.state_dict()[key], value)


def test_missing_key_names_the_file_and_the_key(tmp_path: Path) -> None:
    state = Tiny().state_dict()
    del state["conv.bias"]
    path = _saved(tmp_path, state, "broken_teacher.pth")
    with pytest.raises(CheckpointError, match=r"broken_teacher\.pth.*1 missing keys.*conv\.bias"):
        load_teacher_weights(Tiny(), path)


def test_unexpected_key_and_shape_mismatch_raise(tmp_path: Path) -> None:
    state = Tiny().state_dict()
    state["extra.weight"] = torch.zeros(1)
    with pytest.raises(CheckpointError, match=r"unexpected keys.*extra\.weight"):
        load_teacher_weights(Tiny(), _saved(tmp_path, state, "a.pth"))
    state = Tiny().state_dict()
    state["conv.weight"] = torch.zeros(5, 3, 1, 1)
    with pytest.raises(CheckpointError, match=r"shape mismatches.*conv\.weight: file \(5, 3, 1, 1\)"):
        load_teacher_weights(Tiny(), _saved(tmp_path, state, "b.pth"))


def test_unreadable_and_absent_files_raise(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "nope.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        read_checkpoint(tmp_path / "junk.pth")
    with pytest.raises(CheckpointError, match="non-tensor"):
        read_checkpoint(_saved(tmp_path, {"conv.weight": torch.zeros(1), "epoch": 3}))


def test_real_teacher_without_checkpoint_refuses_random_weights() -> None:
    with pytest.raises(CheckpointError, match="needs checkpoint"):
        build_teacher(TeacherConfig(name="dinov2_vitb14"))


def test_unknown_teacher_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown teacher 'vit_huge'.*dinov2_vitb14.*resnet50"):
        build_teacher(TeacherConfig(name="vit_huge"))
