"""transformers' DINOv2 and ResNet layouts <-> ours: configs and state dicts, as pure functions.

An HF folder holds `Dinov2Model` or `ResNetModel` weights (or a `*ForImageClassification` around them,
keys under `dinov2.` / `resnet.` plus a `classifier.` head, dropped here). The files keep the layout of
the hub checkpoints, which transformers 5 still writes with `save_pretrained`:

    ours (official DINOv2)          HF file (Dinov2Model)
    cls_token, mask_token           embeddings.cls_token, embeddings.mask_token
    pos_embed                       embeddings.position_embeddings
    patch_embed.proj                embeddings.patch_embeddings.projection
    blocks.N.norm1 / norm2          encoder.layer.N.norm1 / norm2
    blocks.N.attn.qkv               encoder.layer.N.attention.attention.{query,key,value}, stacked q;k;v
    blocks.N.attn.proj              encoder.layer.N.attention.output.dense
    blocks.N.ls1.gamma / ls2.gamma  encoder.layer.N.layer_scale1.lambda1 / layer_scale2.lambda1
    blocks.N.mlp.fc1 / fc2          encoder.layer.N.mlp.fc1 / fc2
    norm                            layernorm

    ours (torchvision ResNet)       HF file (ResNetModel)
    conv1 / bn1                     embedder.embedder.convolution / normalization
    layer{S+1}.B.conv{K+1} / bn{K+1} encoder.stages.S.layers.B.layer.K.convolution / normalization
    layer{S+1}.B.downsample.0 / .1  encoder.stages.S.layers.B.shortcut.convolution / normalization

transformers 5's in-memory names (`attention.q_proj`, `k_proj`, `v_proj`, `o_proj`) are accepted too.
The configs are checked to be architectures our definitions express; anything else (SwiGLU FFN,
register tokens, basic-block or other-width ResNets) is refused naming config.json.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import torch

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.resnet import STAGE_SHAPES, ResNetConfig
from superflow.pipeline.teachers.vit import VitConfig

HEAD_PREFIXES = ("classifier.",)
BASE_PREFIXES = {"dinov2": "dinov2.", "resnet": "resnet."}
RESNET50_WIDTHS = [width for width, _ in STAGE_SHAPES.values()]

_VIT_TOP = {
    "embeddings.cls_token": "cls_token",
    "embeddings.mask_token": "mask_token",
    "embeddings.position_embeddings": "pos_embed",
    "embeddings.patch_embeddings.projection.weight": "patch_embed.proj.weight",
    "embeddings.patch_embeddings.projection.bias": "patch_embed.proj.bias",
    "layernorm.weight": "norm.weight",
    "layernorm.bias": "norm.bias",
}
# Per block, the HF name after `encoder.layer.N.` -> ours after `blocks.N.` (as a name or a name prefix);
# query, key and value are stacked into our fused qkv apart.
_VIT_BLOCK = {
    "norm1": "norm1",
    "attention.output.dense": "attn.proj",
    "layer_scale1.lambda1": "ls1.gamma",
    "norm2": "norm2",
    "mlp.fc1": "mlp.fc1",
    "mlp.fc2": "mlp.fc2",
    "layer_scale2.lambda1": "ls2.gamma",
}
_QKV = ("query", "key", "value")
_QKV_PREFIX = "attention.attention."
# transformers 5's module names -> the file layout.
_V5_NAMES = (
    (".attention.q_proj.", ".attention.attention.query."),
    (".attention.k_proj.", ".attention.attention.key."),
    (".attention.v_proj.", ".attention.attention.value."),
    (".attention.o_proj.", ".attention.output.dense."),
)
_HF_BLOCK = re.compile(r"^encoder\.layer\.(\d+)\.(.+)$")
_OUR_BLOCK = re.compile(r"^blocks\.(\d+)\.(.+)$")


def _config_error(source: str, what: str) -> CheckpointError:
    return CheckpointError(f"{source}: {what}; the hf teacher supports DINOv2 (Dinov2Model) and ResNet-50-style "
                           "bottleneck ResNets (ResNetModel). Export other models to ONNX (features.teacher.name=onnx)")


def vit_config_from_dinov2(config: Any, *, source: str) -> VitConfig:
    """Our VitConfig for a transformers `Dinov2Config`; CheckpointError when ours cannot express it."""
    checks = {
        "use_swiglu_ffn": (config.use_swiglu_ffn, False),
        "hidden_act": (config.hidden_act, "gelu"),
        "qkv_bias": (config.qkv_bias, True),
        "num_channels": (config.num_channels, 3),
    }
    for key, (found, wanted) in checks.items():
        if found != wanted:
            raise _config_error(source, f"{key}={found!r} (our DINOv2 definition has {key}={wanted!r})")
    image_size, patch_size = config.image_size, config.patch_size
    if not isinstance(image_size, int) or not isinstance(patch_size, int) or image_size % patch_size:
        raise _config_error(source, f"image_size={image_size!r} is not an int multiple of patch_size={patch_size!r}")
    if config.hidden_size % config.num_attention_heads:
        raise _config_error(source, f"hidden_size={config.hidden_size} is not divisible by "
                                    f"num_attention_heads={config.num_attention_heads}")
    return VitConfig(
        embed_dim=config.hidden_size,
        depth=config.num_hidden_layers,
        num_heads=config.num_attention_heads,
        mlp_ratio=float(config.mlp_ratio),
        patch_size=patch_size,
        pos_grid=image_size // patch_size,
        layerscale_init=float(config.layerscale_value),
        layer_norm_eps=float(config.layer_norm_eps),
    )


def resnet_config_from_hf(config: Any, *, out_layer: str, source: str) -> ResNetConfig:
    """Our ResNetConfig for a transformers `ResNetConfig` (any depths, ResNet-50 widths, stride in the 3x3)."""
    checks = {
        "layer_type": (config.layer_type, "bottleneck"),
        "embedding_size": (config.embedding_size, 64),
        "hidden_sizes": (list(config.hidden_sizes), RESNET50_WIDTHS),
        "hidden_act": (config.hidden_act, "relu"),
        "downsample_in_first_stage": (config.downsample_in_first_stage, False),
        "downsample_in_bottleneck": (getattr(config, "downsample_in_bottleneck", False), False),
        "num_channels": (config.num_channels, 3),
    }
    for key, (found, wanted) in checks.items():
        if found != wanted:
            raise _config_error(source, f"{key}={found!r} (our ResNet definition has {key}={wanted!r})")
    depths = tuple(int(depth) for depth in config.depths)
    if len(depths) != 4 or min(depths) < 1:
        raise _config_error(source, f"depths={list(depths)} (our ResNet has 4 stages of at least one block)")
    return ResNetConfig(layers=depths, out_layer=out_layer)  # type: ignore[arg-type]


def backbone_keys(state: Mapping[str, torch.Tensor], model_type: str) -> dict[str, torch.Tensor]:
    """Strip a `*ForImageClassification` wrapper (`dinov2.` / `resnet.`) and drop its classifier head."""
    prefix = BASE_PREFIXES[model_type]
    if any(key.startswith(prefix) for key in state):
        state = {key[len(prefix):]: value for key, value in state.items() if key.startswith(prefix)}
    return {key: value for key, value in state.items() if not key.startswith(HEAD_PREFIXES)}


def _renamed(rest: str, names: Mapping[str, str]) -> str | None:
    """`rest` with its leading name (a whole key or a dotted prefix of it) renamed; None if none applies."""
    for old, new in names.items():
        if rest == old:
            return new
        if rest.startswith(old + "."):
            return new + rest[len(old):]
    return None


def _file_layout(key: str) -> str:
    for new, old in _V5_NAMES:
        key = key.replace(new, old)
    return key


def vit_state_from_dinov2(state: Mapping[str, torch.Tensor], *, source: str) -> dict[str, torch.Tensor]:
    """A Dinov2Model state dict (file or transformers-5 names) in our (official DINOv2) key layout.

    Keys outside the known layout are kept under their HF name, so the strict check that follows
    reports them as unexpected. A missing mask_token (`use_mask_token=False`) becomes zeros: it is
    used only by DINOv2's masked training, never at inference.
    """
    out: dict[str, torch.Tensor] = {}
    qkv: dict[tuple[str, str], dict[str, torch.Tensor]] = {}
    for hf_key, value in state.items():
        key = _file_layout(hf_key)
        match = _HF_BLOCK.match(key)
        rest = match.group(2) if match else ""
        parts = rest[len(_QKV_PREFIX):].split(".") if rest.startswith(_QKV_PREFIX) else []
        if key in _VIT_TOP:
            out[_VIT_TOP[key]] = value
        elif match and len(parts) == 2 and parts[0] in _QKV:
            qkv.setdefault((match.group(1), parts[1]), {})[parts[0]] = value
        elif match and (ours := _renamed(rest, _VIT_BLOCK)) is not None:
            out[f"blocks.{match.group(1)}.{ours}"] = value
        else:
            out[hf_key] = value
    for (block, kind), tensors in qkv.items():
        if set(tensors) != set(_QKV):
            raise CheckpointError(f"{source}: encoder.layer.{block} has attention {kind}s for {sorted(tensors)} "
                                  "only, expected query, key and value")
        out[f"blocks.{block}.attn.qkv.{kind}"] = torch.cat([tensors[name] for name in _QKV], dim=0)
    if "mask_token" not in out and "cls_token" in out:
        out["mask_token"] = torch.zeros(1, out["cls_token"].shape[-1], dtype=out["cls_token"].dtype)
    return out


def dinov2_state_from_vit(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The inverse: our (official DINOv2 `.pth`) layout -> the Dinov2Model file layout."""
    top = {ours: hf for hf, ours in _VIT_TOP.items()}
    block_names = {ours: hf for hf, ours in _VIT_BLOCK.items()}
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        match = _OUR_BLOCK.match(key)
        rest = match.group(2) if match else ""
        if key in top:
            out[top[key]] = value
        elif match and rest in ("attn.qkv.weight", "attn.qkv.bias"):
            kind = rest.rsplit(".", 1)[1]
            for part, chunk in zip(_QKV, value.chunk(3, dim=0)):
                out[f"encoder.layer.{match.group(1)}.{_QKV_PREFIX}{part}.{kind}"] = chunk.clone()
        elif match and (hf := _renamed(rest, block_names)) is not None:
            out[f"encoder.layer.{match.group(1)}.{hf}"] = value
        else:
            raise CheckpointError(f"key {key!r} is not part of the DINOv2 layout")
    return out


_RESNET_STEM = {"embedder.embedder.convolution": "conv1", "embedder.embedder.normalization": "bn1"}
_RESNET_SHORTCUT = {"shortcut.convolution": "downsample.0", "shortcut.normalization": "downsample.1"}
_RESNET_BLOCK = re.compile(r"^encoder\.stages\.(\d+)\.layers\.(\d+)\.(.+)$")
_RESNET_CONV = re.compile(r"^layer\.(\d+)\.(convolution|normalization)\.(.+)$")


def _resnet_key(hf_key: str) -> str:
    """One ResNetModel key in the torchvision layout; an unknown key is kept, so the strict check names it."""
    stem = _renamed(hf_key, _RESNET_STEM)
    if stem is not None:
        return stem
    block = _RESNET_BLOCK.match(hf_key)
    if block is None:
        return hf_key
    stage, index, rest = block.groups()
    prefix = f"layer{int(stage) + 1}.{index}."  # HF stages count from 0, torchvision's layers from 1
    conv = _RESNET_CONV.match(rest)
    if conv is not None:
        kind = "conv" if conv.group(2) == "convolution" else "bn"
        return f"{prefix}{kind}{int(conv.group(1)) + 1}.{conv.group(3)}"
    shortcut = _renamed(rest, _RESNET_SHORTCUT)
    return prefix + shortcut if shortcut is not None else hf_key


def resnet_state_from_hf(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A ResNetModel state dict in our (torchvision) key layout."""
    return {_resnet_key(key): value for key, value in state.items()}
