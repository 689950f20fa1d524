"""The teachers by name: one plain dict of factories, and `build_teacher` that looks a name up in it.

Every real teacher needs its released weights (`checkpoint`: a `.pth`, an `.onnx`, or for "hf" a Hugging
Face folder or cached hub id): nothing is downloaded, and a real
architecture is never run with random weights. The only random-init teacher is "demo", whose name says so.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.base import Teacher, TorchTeacher, check_teacher
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.pipeline.teachers.checkpoints import load_teacher_weights
from superflow.pipeline.teachers.demo import DEMO_FEATURE_DIM, DEMO_STRIDE, DEMO_TEACHER_NAME, DemoCNN
from superflow.pipeline.teachers.hf_teacher import build_hf_teacher
from superflow.pipeline.teachers.onnx_teacher import OnnxTeacher
from superflow.pipeline.teachers.resnet import ResNet, ResNetConfig
from superflow.pipeline.teachers.vit import VIT_CONFIGS, DinoVisionTransformer
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)


def _require_checkpoint(config: TeacherConfig) -> str:
    if not config.checkpoint:
        raise CheckpointError(
            f"teacher {config.name!r} needs checkpoint=<path to its released weights> (nothing is downloaded); "
            f"use name='demo' for a labelled random-init run"
        )
    return config.checkpoint


def _build_dinov2(config: TeacherConfig) -> Teacher:
    checkpoint = _require_checkpoint(config)  # before building: ViT-L takes seconds to allocate
    vit_config = VIT_CONFIGS[config.name]
    module = DinoVisionTransformer(vit_config)
    load_teacher_weights(module, checkpoint)
    return TorchTeacher(
        name=config.name,
        module=module,
        feature_dim=vit_config.embed_dim,
        stride=vit_config.patch_size,
        input_size=tuple(config.input_size),
        device=config.device,
    )


def _build_resnet50(config: TeacherConfig) -> Teacher:
    checkpoint = _require_checkpoint(config)
    resnet_config = ResNetConfig(out_layer=config.resnet_out_layer)
    module = ResNet(resnet_config)
    # fc.* is the ImageNet classifier (torchvision) or the MoCo projection MLP: not part of the teacher.
    load_teacher_weights(module, checkpoint, drop_prefixes=("fc.",))
    suffix = "" if resnet_config.out_layer == "layer4" else f".{resnet_config.out_layer}"
    return TorchTeacher(
        name=f"resnet50{suffix}",
        module=module,
        feature_dim=resnet_config.feature_dim,
        stride=resnet_config.stride,
        input_size=tuple(config.input_size),
        device=config.device,
    )


def _build_onnx(config: TeacherConfig) -> Teacher:
    return OnnxTeacher(_require_checkpoint(config), input_size=tuple(config.input_size))


def _build_demo(config: TeacherConfig) -> Teacher:
    logger.warning("building the random-init demo teacher: its features carry no learned knowledge")
    return TorchTeacher(
        name=DEMO_TEACHER_NAME,
        module=DemoCNN(),
        feature_dim=DEMO_FEATURE_DIM,
        stride=DEMO_STRIDE,
        input_size=tuple(config.input_size),
        device=config.device,
    )


TeacherFactory = Callable[[TeacherConfig], Teacher]

TEACHERS: dict[str, TeacherFactory] = {
    "dinov2_vits14": _build_dinov2,
    "dinov2_vitb14": _build_dinov2,
    "dinov2_vitl14": _build_dinov2,
    "resnet50": _build_resnet50,
    "onnx": _build_onnx,
    "hf": build_hf_teacher,
    "demo": _build_demo,
}


def check_device(device: str) -> None:
    """ConfigError unless torch can place a teacher on `device` here (a CUDA index this machine has)."""
    import torch

    fix = "set features.teacher.device=cpu (or a device this machine has)"
    try:
        parsed = torch.device(device)
    except (RuntimeError, ValueError) as error:
        raise ConfigError(f"features.teacher.device={device!r} is not a torch device ({error}); {fix}") from None
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (parsed.index or 0) >= count:
            raise ConfigError(f"features.teacher.device={device!r}: this machine has {count} CUDA device(s) "
                              f"torch can use; {fix}")
    elif parsed.type != "cpu":
        raise ConfigError(f"features.teacher.device={device!r}: only cpu and cuda[:N] teachers are supported; {fix}")


def build_teacher(config: TeacherConfig) -> Teacher:
    """Build the teacher `config.name` (see TeacherConfig); an unknown name raises ConfigError, weights
    that hold NaN or give no usable features on the probe image CheckpointError (`check_teacher`)."""
    factory = TEACHERS.get(config.name)
    if factory is None:
        raise ConfigError(f"unknown teacher {config.name!r}; known teachers: {sorted(TEACHERS)}")
    check_device(config.device)
    teacher = factory(config)
    check_teacher(teacher, config.checkpoint or f"the {config.name} teacher's built-in weights")
    logger.info(
        "teacher %s: E=%d stride=%d input=%s", teacher.name, teacher.feature_dim, teacher.stride, teacher.input_size
    )
    return teacher
