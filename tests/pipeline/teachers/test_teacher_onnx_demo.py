"""The demo teacher (labelled, deterministic), its ONNX export, the onnx backend, and preprocessing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from tests.pipeline.teachers.teacher_helpers import randomise
from torch import nn

from superflow.pipeline.base.errors import FeatureError
from superflow.pipeline.teachers.base import IMAGENET_MEAN, IMAGENET_STD, Teacher, TorchTeacher, imagenet_preprocess
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.demo import DEMO_TEACHER_NAME, DemoCNN
from superflow.pipeline.teachers.onnx_teacher import OnnxTeacher, export_onnx
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.pipeline.teachers.vit import DinoVisionTransformer, VitConfig


def test_demo_teacher_is_labelled_and_shaped() -> None:
    teacher = build_teacher(TeacherConfig(name="demo"))
    assert isinstance(teacher, Teacher)
    assert teacher.name == DEMO_TEACHER_NAME == "demo-random-init"
    assert (teacher.feature_dim, teacher.stride, teacher.input_size) == (64, 8, (224, 448))
    features = teacher(torch.zeros(2, 3, 224, 448))
    assert features.shape == (2, 64, 28, 56)


def test_demo_weights_do_not_depend_on_the_global_rng() -> None:
    torch.manual_seed(1)
    first = DemoCNN().state_dict()
    torch.manual_seed(2)
    second = DemoCNN().state_dict()
    for key in first:
        torch.testing.assert_close(first[key], second[key], atol=0, rtol=0)
    assert float(first["layers.0.weight"].std()) > 0.1  # He init, not zeros


def test_onnx_export_of_demo_gives_the_same_features(tmp_path: Path) -> None:
    demo = build_teacher(TeacherConfig(name="demo", input_size=(64, 96)))
    path = export_onnx(demo, tmp_path / "demo.onnx")
    teacher = build_teacher(TeacherConfig(name="onnx", checkpoint=str(path), input_size=(64, 96)))
    assert isinstance(teacher, OnnxTeacher)
    assert teacher.name == DEMO_TEACHER_NAME  # the label survives the export
    assert (teacher.feature_dim, teacher.stride) == (64, 8)
    images = torch.randn(3, 3, 64, 96, generator=torch.Generator().manual_seed(31))  # batch axis is dynamic
    torch.testing.assert_close(teacher(images), demo(images), atol=1e-4, rtol=0)
    assert OnnxTeacher(path).input_size == (64, 96)  # read from the file's metadata


def test_a_failed_onnx_export_leaves_the_earlier_file_and_no_temporary(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    demo = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    path = export_onnx(demo, tmp_path / "demo.onnx")
    before = path.read_bytes()

    def killed(*args, **kwargs):  # type: ignore[no-untyped-def]
        Path(args[2]).write_bytes(b"half an onnx file")  # what a kill mid-export leaves
        raise KeyboardInterrupt

    monkeypatch.setattr(torch.onnx, "export", killed)
    with pytest.raises(KeyboardInterrupt):
        export_onnx(demo, path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["demo.onnx"]
    with pytest.raises(KeyboardInterrupt):
        export_onnx(demo, tmp_path / "new.onnx")
    assert not (tmp_path / "new.onnx").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["demo.onnx"]


def test_onnx_export_of_a_vit_keeps_the_resampled_position_embeddings(tmp_path: Path) -> None:
    module = randomise(DinoVisionTransformer(VitConfig(embed_dim=32, depth=1, num_heads=2)), seed=32)
    vit = TorchTeacher(name="vit-tiny", module=module, feature_dim=32, stride=14, input_size=(28, 70))
    teacher = OnnxTeacher(export_onnx(vit, tmp_path / "vit.onnx"))
    assert (teacher.name, teacher.feature_dim, teacher.stride) == ("vit-tiny", 32, 14)
    images = torch.randn(2, 3, 28, 70, generator=torch.Generator().manual_seed(33))
    torch.testing.assert_close(teacher(images), vit(images), atol=1e-4, rtol=0)


class _Named(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :2, ::4, ::4]


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_onnx_file_with_other_input_name_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.onnx"
    torch.onnx.export(_Named(), (torch.zeros(1, 3, 8, 8),), str(path), input_names=["pixels"], dynamo=False)
    with pytest.raises(FeatureError, match="one input named 'image'"):
        OnnxTeacher(path, input_size=(8, 8))


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_onnx_without_metadata_uses_the_static_shape_and_file_name(tmp_path: Path) -> None:
    path = tmp_path / "stride4.onnx"
    torch.onnx.export(_Named(), (torch.zeros(1, 3, 8, 16),), str(path), input_names=["image"], dynamo=False)
    assert not onnx.load(str(path)).metadata_props
    teacher = OnnxTeacher(path)
    assert (teacher.name, teacher.input_size, teacher.feature_dim, teacher.stride) == ("onnx:stride4", (8, 16), 2, 4)


def test_preprocess_resizes_and_normalises_with_imagenet_statistics() -> None:
    image = np.zeros((90, 160, 3), np.uint8)
    image[..., 0] = 255  # pure red
    tensor = imagenet_preprocess(image, (28, 56))
    assert tensor.shape == (3, 28, 56) and tensor.dtype == torch.float32
    red = (1.0, 0.0, 0.0)
    expected = [(value - mean) / std for value, mean, std in zip(red, IMAGENET_MEAN, IMAGENET_STD)]
    torch.testing.assert_close(tensor.mean(dim=(1, 2)), torch.tensor(expected), atol=1e-5, rtol=0)
    with pytest.raises(FeatureError, match="uint8"):
        imagenet_preprocess(image.astype(np.float32), (28, 56))


def test_teacher_refuses_a_batch_of_the_wrong_size() -> None:
    teacher = TorchTeacher(name="demo", module=DemoCNN(), feature_dim=64, stride=8, input_size=(64, 64))
    with pytest.raises(FeatureError, match=r"expected images of size \(64, 64\)"):
        teacher(torch.zeros(1, 3, 32, 64))
    with pytest.raises(FeatureError, match="not a multiple of the stride"):
        TorchTeacher(name="demo", module=DemoCNN(), feature_dim=64, stride=8, input_size=(60, 64))
