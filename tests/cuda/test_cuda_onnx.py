"""The onnx superpixel backend and the ONNX teacher on onnxruntime's CUDA provider, where present."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from torch import nn

from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.settings import OnnxConfig
from superflow.pipeline.teachers.base import TorchTeacher
from superflow.pipeline.teachers.onnx_teacher import OnnxTeacher, export_onnx
from tests.cuda.cuda_helpers import DEVICE, NEEDS_CUDA
from tests.pipeline.superpixels.superpixel_onnx_models import ColourLogits, export, stripes

pytestmark = NEEDS_CUDA

CUDA_EP = "CUDAExecutionProvider"


def providers() -> list[str]:
    """CUDA first (then CPU) on a GPU; the CPU provider alone on the stand-in."""
    if DEVICE.type != "cuda":
        return ["CPUExecutionProvider"]
    if CUDA_EP not in ort.get_available_providers():
        pytest.skip(f"onnxruntime {ort.__version__} has no {CUDA_EP} (install onnxruntime-gpu); available: "
                    f"{ort.get_available_providers()}")
    return [CUDA_EP, "CPUExecutionProvider"]


def test_onnx_superpixels_on_the_gpu_provider_give_the_known_classes(tmp_path: Path) -> None:
    wanted = providers()
    path = export(ColourLogits(pool=4), tmp_path / "logits.onnx")
    image, classes, _ = stripes()
    gpu = OnnxBackend(OnnxConfig(str(path), providers=tuple(wanted)))
    assert gpu.providers[0] == wanted[0]
    result = gpu.batch([image, image[:, ::-1].copy()])
    np.testing.assert_array_equal(result[0].class_map, classes)
    np.testing.assert_array_equal(result[1].class_map, classes[:, ::-1])
    cpu = OnnxBackend(OnnxConfig(str(path), providers=("CPUExecutionProvider",)))(image)
    np.testing.assert_array_equal(cpu.segments, result[0].segments)


class _Patchify(nn.Module):
    """A stride-4 conv teacher: (B, 3, H, W) -> (B, 8, H/4, W/4)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 8, kernel_size=4, stride=4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.conv(x))


def test_onnx_teacher_on_the_gpu_provider_matches_the_torch_teacher_on_the_gpu(tmp_path: Path) -> None:
    wanted = providers()
    torch.manual_seed(0)
    module = _Patchify()
    torch_teacher = TorchTeacher(name="patchify", module=module, feature_dim=8, stride=4, input_size=(32, 48),
                                 device=str(DEVICE))
    path = export_onnx(torch_teacher, tmp_path / "teacher.onnx")
    onnx_teacher = OnnxTeacher(path, providers=wanted)
    assert onnx_teacher._session.get_providers()[0] == wanted[0]  # the session did take the GPU provider
    assert (onnx_teacher.feature_dim, onnx_teacher.stride, onnx_teacher.name) == (8, 4, "patchify")
    images = torch.randn((3, 3, 32, 48))
    got = onnx_teacher(images)
    want = torch_teacher(images.to(DEVICE))
    assert want.device.type == DEVICE.type and got.shape == (3, 8, 8, 12)
    torch.testing.assert_close(got, want.float().cpu(), rtol=1e-4, atol=1e-4)
