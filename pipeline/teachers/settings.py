"""The teacher's settings: a plain frozen dataclass, importable without building any network."""

from __future__ import annotations

from dataclasses import dataclass

from superflow.schemas.errors import ConfigError


@dataclass(frozen=True)
class TeacherConfig:
    """Which teacher to build and how.

    Attributes:
        name: a key of TEACHERS.
        checkpoint: the weights file (.pth) for dinov2_* and resnet50, the .onnx file for "onnx", a
            Hugging Face model folder (config.json + model.safetensors) or a hub id in the local HF cache
            (facebook/dinov2-base) for "hf"; unused by "demo".
        input_size: (H, W) of the network input; a multiple of the teacher's stride (14 for DINOv2).
        resnet_out_layer: which ResNet stage gives the features ("layer1".."layer4"), for "resnet50"
            and an "hf" ResNet.
        device: torch device of the torch teachers ("cpu", "cuda", "cuda:1").
    """

    name: str = "dinov2_vitb14"
    checkpoint: str | None = None
    input_size: tuple[int, int] = (224, 448)
    resnet_out_layer: str = "layer4"
    device: str = "cpu"

    def __post_init__(self) -> None:
        size = self.input_size
        if len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in size):
            raise ConfigError(f"features.teacher.input_size must be (H, W) with sides >= 1, got {list(size)}")
