"""The `hf` teacher: a Hugging Face DINOv2 or ResNet folder (or cached hub id) run on our own definitions.

`features.teacher.name=hf features.teacher.checkpoint=DIR_OR_HUB_ID`. The folder's config.json says
which architecture (`model_type` dinov2 or resnet) and its sizes, read through transformers' own
config classes (so keys an older file omits get transformers' defaults); model.safetensors is read with
safetensors (no pickle), its keys mapped onto our ViT / ResNet (`hf_convert.py`) and checked strictly,
as a `.pth` is. The network that runs is then the one the `.pth` teachers run: the same patch grid,
ImageNet normalisation, stride and output (DINOv2's final-norm patch tokens; the ResNet stage
`resnet_out_layer`), and for DINOv2 the official position-embedding resampling, so an HF folder and the
official `.pth` of one model give the same features. (transformers' Dinov2Model resamples them without
DINOv2's 0.1 offset, which changes the features at grids other than the trained 37 x 37; see
docs/FEATURES.md.)
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from torch import nn

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.base import IMAGENET_MEAN, IMAGENET_STD, Teacher, TorchTeacher
from superflow.pipeline.teachers.checkpoints import check_finite, check_state_dict
from superflow.pipeline.teachers.hf_convert import (
    backbone_keys,
    resnet_config_from_hf,
    resnet_state_from_hf,
    vit_config_from_dinov2,
    vit_state_from_dinov2,
)
from superflow.pipeline.teachers.hf_source import (
    HF_TEACHER_NAME,
    INSTALL_HINT,
    WEIGHTS_INDEX_FILE,
    HfFolder,
    check_normalisation,
    read_hf_config,
    resolve_hf_folder,
    weight_files,
)
from superflow.pipeline.teachers.resnet import ResNet
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.pipeline.teachers.vit import DinoVisionTransformer

logger = logging.getLogger(__name__)

MODEL_TYPES = ("dinov2", "resnet")


def read_safetensors(paths: tuple[Path, ...]) -> dict[str, torch.Tensor]:
    """Every tensor of the safetensors files (an index file among them is skipped), on the CPU.

    Raises:
        CheckpointError: naming the file that is unreadable or not safetensors, or a key in two shards.
    """
    try:
        from safetensors.torch import load_file
    except ImportError as error:
        raise CheckpointError(f"the hf teacher reads safetensors: {INSTALL_HINT}") from error
    state: dict[str, torch.Tensor] = {}
    for path in paths:
        if path.name == WEIGHTS_INDEX_FILE:
            continue
        if not path.is_file():
            raise CheckpointError(f"{path} does not exist (its index names it); copy every shard of the model")
        try:
            tensors = load_file(str(path), device="cpu")
        except Exception as error:  # safetensors raises its own untyped SafetensorError for bad files
            raise CheckpointError(f"cannot read {path} as safetensors: {error}") from error
        check_finite(tensors, source=str(path))  # named as in the file, before the conversion renames them
        repeated = sorted(set(tensors) & set(state))
        if repeated:
            raise CheckpointError(f"{path}: keys {repeated[:5]} are also in another shard of the model")
        state.update(tensors)
    return state


def transformers_config(data: dict[str, Any], source: HfFolder) -> Any:
    """transformers' config object for config.json's content (its defaults fill omitted keys)."""
    model_type = data["model_type"]
    if model_type not in MODEL_TYPES:
        raise CheckpointError(
            f"{source.config_file}: model_type {model_type!r} is not supported by the hf teacher (supported: "
            f"{list(MODEL_TYPES)}); export the model to ONNX and use features.teacher.name=onnx"
        )
    try:
        from transformers import AutoConfig
    except ImportError as error:
        raise CheckpointError(f"the hf teacher reads config.json with transformers: {INSTALL_HINT}") from error
    try:
        return AutoConfig.for_model(**data)
    except Exception as error:  # transformers' validation raises several untyped errors
        raise CheckpointError(f"{source.config_file} is not a valid {model_type} config: {error}") from error


def load_converted(module: nn.Module, state: dict[str, torch.Tensor], *, source: str) -> None:
    """Load a converted state dict strictly (keys and shapes exactly the definition's), as float32."""
    check_state_dict(state, module, source=source)
    floats = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    module.load_state_dict(floats, strict=False)
    logger.info("loaded %d tensors from %s into %s", len(floats), source, type(module).__name__)


def build_hf_teacher(config: TeacherConfig) -> Teacher:
    """The teacher of the HF folder or cached hub id `config.checkpoint` (see the module docstring).

    Raises:
        CheckpointError: no checkpoint, an absent folder or uncached hub id, an unsupported
            architecture, unreadable files, or weights that do not match config.json.
    """
    if not config.checkpoint:
        raise CheckpointError(f"teacher {HF_TEACHER_NAME!r} needs checkpoint=<a Hugging Face model folder or a "
                              "cached hub id such as facebook/dinov2-base>; nothing is downloaded")
    source = resolve_hf_folder(config.checkpoint)
    data = read_hf_config(source)
    hf_config = transformers_config(data, source)
    check_normalisation(source, IMAGENET_MEAN, IMAGENET_STD)
    files = weight_files(source)
    state = backbone_keys(read_safetensors(files), data["model_type"])
    origin = str(files[0])
    if data["model_type"] == "dinov2":
        vit_config = vit_config_from_dinov2(hf_config, source=str(source.config_file))
        module: nn.Module = DinoVisionTransformer(vit_config)
        load_converted(module, vit_state_from_dinov2(state, source=origin), source=origin)
        name, feature_dim, stride = f"hf:{source.label}", vit_config.embed_dim, vit_config.patch_size
    else:
        resnet_config = resnet_config_from_hf(hf_config, out_layer=config.resnet_out_layer,
                                              source=str(source.config_file))
        module = ResNet(resnet_config)
        load_converted(module, resnet_state_from_hf(state), source=origin)
        suffix = "" if resnet_config.out_layer == "layer4" else f".{resnet_config.out_layer}"
        name, feature_dim, stride = f"hf:{source.label}{suffix}", resnet_config.feature_dim, resnet_config.stride
    return TorchTeacher(name=name, module=module, feature_dim=feature_dim, stride=stride,
                        input_size=tuple(config.input_size), device=config.device)
