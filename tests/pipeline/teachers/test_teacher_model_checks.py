"""Teacher weights are checked when they are loaded (issue 20.3): NaN or infinite tensors are refused
naming the file and the tensor, and every teacher is run once on a probe image, whose features must be
finite and not all equal (weights of 1e30 load without complaint and give NaN or constant features)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file
from tests.pipeline.teachers.hf_helpers import save_folder, tiny_dinov2
from tests.pipeline.teachers.teacher_helpers import randomise
from torch import nn

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.base import TorchTeacher, check_teacher
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights, read_checkpoint
from superflow.pipeline.teachers.settings import TeacherConfig


class Tiny(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 4, 1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.conv(images)


def test_a_checkpoint_holding_nan_is_refused_naming_the_file_and_the_tensor(tmp_path: Path) -> None:
    state = randomise(Tiny(), seed=3).state_dict()
    state["conv.weight"][0, 0, 0, 0] = float("nan")
    state["conv.weight"][1, 1, 0, 0] = float("inf")
    path = tmp_path / "nan.pth"
    torch.save(state, path)
    with pytest.raises(CheckpointError, match=rf"{path}: tensor 'conv.weight' holds 2 NaN or infinite values \(of 12\)"
                                              r".*copy the released checkpoint again"):
        load_teacher_weights(Tiny(), path)


class Pickled:
    """Not a tensor: torch.load(weights_only=True) refuses it (and would advise weights_only=False)."""


def test_a_pickled_object_is_refused_in_one_line_without_torchs_advice(tmp_path: Path) -> None:
    path = tmp_path / "object.pth"
    torch.save({"conv.weight": torch.zeros(1), "extra": Pickled()}, path)
    with pytest.raises(CheckpointError) as caught:
        read_checkpoint(path)
    message = str(caught.value)
    assert "\n" not in message and "weights_only=False" not in message and "allowlist" not in message.lower()
    assert f"cannot read teacher checkpoint {path}: it holds a " in message and "refused without running it" in message


def _hf_folder(tmp_path: Path, scale: float | None = None, nan: bool = False) -> Path:
    folder = save_folder(tiny_dinov2(), tmp_path / "dinov2-tiny")
    weights = folder / "model.safetensors"
    state = load_file(str(weights))
    key = next(k for k in sorted(state) if k.endswith("query.weight"))
    if nan:
        state[key][0, 0] = float("nan")
    if scale is not None:
        state = {k: v * scale if v.is_floating_point() else v for k, v in state.items()}
    save_file(state, str(weights), metadata={"format": "pt"})
    return folder


def test_an_hf_folder_with_nan_weights_is_refused_naming_its_file(tmp_path: Path) -> None:
    folder = _hf_folder(tmp_path, nan=True)
    with pytest.raises(CheckpointError, match=rf"{folder / 'model.safetensors'}: tensor '.*' holds 1 NaN"):
        build_teacher(TeacherConfig(name="hf", checkpoint=str(folder), input_size=(70, 70)))


def test_huge_weights_are_refused_on_the_probe_image(tmp_path: Path) -> None:
    folder = _hf_folder(tmp_path, scale=1e30)
    with pytest.raises(CheckpointError, match=rf"teacher hf:dinov2-tiny \({folder}\) gives .* on a probe image"):
        build_teacher(TeacherConfig(name="hf", checkpoint=str(folder), input_size=(70, 70)))


class Zeros(nn.Module):
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return torch.zeros(images.shape[0], 4, images.shape[2] // 2, images.shape[3] // 2)


def test_constant_features_are_refused_and_a_working_teacher_passes() -> None:
    dead = TorchTeacher(name="zeros", module=Zeros(), feature_dim=4, stride=2, input_size=(8, 8))
    with pytest.raises(CheckpointError, match=r"teacher zeros \(w.pth\) gives one value \(0\) for every feature"):
        check_teacher(dead, "w.pth")
    live = TorchTeacher(name="tiny", module=randomise(Tiny(), seed=1), feature_dim=4, stride=1, input_size=(8, 8))
    check_teacher(live, "w.pth")
    assert build_teacher(TeacherConfig(name="demo", input_size=(56, 112))).name == "demo-random-init"
