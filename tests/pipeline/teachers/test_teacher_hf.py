"""The `hf` teacher against transformers' own Dinov2Model and ResNetModel, for the same random weights.

Each architecture is built offline from a small config with seeded random weights, written with
`save_pretrained`, loaded through `features.teacher.name=hf`, and compared at float32 tolerance with
the transformers model that wrote it. The official `.pth` layout converts into the HF one and back.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file
from tests.pipeline.teachers.hf_helpers import (
    TINY_DINOV2,
    dinov2_features,
    save_folder,
    tiny_dinov2,
    tiny_resnet,
)
from tests.pipeline.teachers.teacher_helpers import randomise
from transformers import Dinov2Backbone, Dinov2Config, Dinov2ForImageClassification, Dinov2Model

from superflow.pipeline.base.errors import CheckpointError
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights
from superflow.pipeline.teachers.hf_convert import (
    dinov2_state_from_vit,
    resnet_config_from_hf,
    vit_config_from_dinov2,
    vit_state_from_dinov2,
)
from superflow.pipeline.teachers.hf_source import HfFolder
from superflow.pipeline.teachers.hf_teacher import transformers_config
from superflow.pipeline.teachers.resnet import ResNetConfig as OurResNetConfig
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.pipeline.teachers.vit import VIT_CONFIGS, DinoVisionTransformer, VitConfig


def _images(size: tuple[int, int], seed: int, batch: int = 2) -> torch.Tensor:
    return torch.randn(batch, 3, *size, generator=torch.Generator().manual_seed(seed))


def _hf_teacher(folder: Path, size: tuple[int, int], **options: str):  # type: ignore[no-untyped-def]
    return build_teacher(TeacherConfig(name="hf", checkpoint=str(folder), input_size=size, **options))


def test_dinov2_folder_gives_transformers_features_at_the_trained_grid(tmp_path: Path) -> None:
    model = tiny_dinov2()
    teacher = _hf_teacher(save_folder(model, tmp_path / "dinov2-tiny"), (70, 70))
    assert (teacher.name, teacher.feature_dim, teacher.stride) == ("hf:dinov2-tiny", 32, 14)
    images = _images((70, 70), seed=1)
    features = teacher(images)
    assert features.shape == (2, 32, 5, 5)
    torch.testing.assert_close(features, dinov2_features(model, images))


def test_dinov2_at_another_grid_differs_from_transformers_only_by_the_position_resampling(tmp_path: Path) -> None:
    """Ours resamples the position embeddings as official DINOv2 does (offset 0.1), transformers without
    the offset; with `interpolate_offset=0` our definition gives transformers' features exactly."""
    model = tiny_dinov2()
    teacher = _hf_teacher(save_folder(model, tmp_path / "m"), (28, 56))
    images = _images((28, 56), seed=2)
    theirs = dinov2_features(model, images)
    assert (teacher(images) - theirs).abs().max() > 1e-3  # the documented difference, still there
    like_transformers = DinoVisionTransformer(dataclasses.replace(teacher.module.config, interpolate_offset=0.0))
    like_transformers.load_state_dict(teacher.module.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(like_transformers.eval()(images), theirs)


def test_official_pth_layout_converts_into_transformers_and_back(tmp_path: Path) -> None:
    ours = randomise(DinoVisionTransformer(VitConfig(embed_dim=32, depth=2, num_heads=4, pos_grid=5)), seed=3)
    hf_state = dinov2_state_from_vit(ours.state_dict())
    for key, value in vit_state_from_dinov2(hf_state, source="round trip").items():
        torch.testing.assert_close(value, ours.state_dict()[key], atol=0, rtol=0)
    folder = tmp_path / "from-pth"
    Dinov2Config(**TINY_DINOV2).save_pretrained(str(folder))
    save_file(hf_state, str(folder / "model.safetensors"), metadata={"format": "pt"})
    # transformers' own loading of the converted file: every key used, none missing.
    model, info = Dinov2Model.from_pretrained(str(folder), output_loading_info=True)
    assert not any(info[kind] for kind in ("missing_keys", "unexpected_keys", "mismatched_keys")), info
    images = _images((70, 70), seed=4)
    with torch.no_grad():
        torch.testing.assert_close(dinov2_features(model.eval(), images), ours(images))
    # The same weights as a .pth through the official-layout loader and as an HF folder: one teacher.
    torch.save(ours.state_dict(), tmp_path / "tiny_pretrain.pth")
    from_pth = DinoVisionTransformer(ours.config)
    load_teacher_weights(from_pth, tmp_path / "tiny_pretrain.pth")
    images = _images((28, 56), seed=5)
    with torch.no_grad():
        torch.testing.assert_close(_hf_teacher(folder, (28, 56))(images), from_pth.eval()(images), atol=0, rtol=0)


def test_transformers5_module_names_convert_like_the_file_layout(tmp_path: Path) -> None:
    model = tiny_dinov2()
    folder = save_folder(model, tmp_path / "m")
    in_file = load_file(str(folder / "model.safetensors"))
    assert any(".attention.attention.query." in key for key in in_file)  # what save_pretrained writes
    assert any(".attention.q_proj." in key for key in model.state_dict())  # transformers 5's own names
    from_file = vit_state_from_dinov2(in_file, source="file")
    from_memory = vit_state_from_dinov2(model.state_dict(), source="memory")
    assert sorted(from_file) == sorted(from_memory)
    for key, value in from_file.items():
        torch.testing.assert_close(from_memory[key], value, atol=0, rtol=0)


def test_sharded_folder_loads_like_a_single_file(tmp_path: Path) -> None:
    model = tiny_dinov2()
    sharded = save_folder(model, tmp_path / "sharded", max_shard_size="20KB")
    assert (sharded / "model.safetensors.index.json").is_file() and not (sharded / "model.safetensors").exists()
    assert len(list(sharded.glob("model-*.safetensors"))) > 1
    images = _images((70, 70), seed=6)
    torch.testing.assert_close(_hf_teacher(sharded, (70, 70))(images), dinov2_features(model, images))


@pytest.mark.parametrize(("layer", "index", "dim", "stride"),
                         [("layer4", 4, 2048, 32), ("layer3", 3, 1024, 16), ("layer1", 1, 256, 4)])
def test_resnet_folder_gives_transformers_features(tmp_path: Path, layer: str, index: int, dim: int,
                                                   stride: int) -> None:
    """Our torchvision-layout ResNet holds ResNetModel's weights exactly (stride in the 3x3, as HF's default)."""
    model = tiny_resnet()
    teacher = _hf_teacher(save_folder(model, tmp_path / "resnet-tiny"), (64, 96), resnet_out_layer=layer)
    suffix = "" if layer == "layer4" else f".{layer}"
    assert (teacher.name, teacher.feature_dim, teacher.stride) == (f"hf:resnet-tiny{suffix}", dim, stride)
    images = _images((64, 96), seed=7)
    with torch.no_grad():
        theirs = model(pixel_values=images, output_hidden_states=True).hidden_states[index]
    torch.testing.assert_close(teacher(images), theirs)


def test_image_classification_folders_load_their_backbone(tmp_path: Path) -> None:
    """`*ForImageClassification` files (keys under dinov2. / resnet., a classifier head) give the backbone;
    a Dinov2Backbone file is a Dinov2Model one."""
    resnet = tiny_resnet(classifier=True)
    images = _images((64, 64), seed=8)
    with torch.no_grad():
        theirs = resnet.resnet(pixel_values=images).last_hidden_state
    torch.testing.assert_close(_hf_teacher(save_folder(resnet, tmp_path / "r"), (64, 64))(images), theirs)
    dino = randomise(Dinov2ForImageClassification(Dinov2Config(**TINY_DINOV2, num_labels=3)), seed=9)
    images = _images((70, 70), seed=10)
    teacher = _hf_teacher(save_folder(dino, tmp_path / "d"), (70, 70))
    torch.testing.assert_close(teacher(images), dinov2_features(dino.dinov2.eval(), images))
    backbone = randomise(Dinov2Backbone(Dinov2Config(**TINY_DINOV2)), seed=11)  # same keys as Dinov2Model
    with torch.no_grad():
        last_stage = backbone(pixel_values=images).feature_maps[-1]  # final-norm patch tokens as a map
    torch.testing.assert_close(_hf_teacher(save_folder(backbone, tmp_path / "b"), (70, 70))(images), last_stage)


# The fields of the hub's config.json for facebook/dinov2-{small,base,large} (written by transformers 4.31,
# with `torch_dtype` where transformers 5 writes `dtype`): the paper's ViT-S/B/L-14 teachers.
HUB_DINOV2 = [("dinov2_vits14", "small", 384, 6, 12), ("dinov2_vitb14", "base", 768, 12, 12),
              ("dinov2_vitl14", "large", 1024, 16, 24)]


@pytest.mark.parametrize(("ours", "size", "hidden", "heads", "layers"), HUB_DINOV2)
def test_hub_dinov2_configs_are_our_official_vits(tmp_path: Path, ours: str, size: str, hidden: int, heads: int,
                                                  layers: int) -> None:
    data = {"architectures": ["Dinov2Model"], "attention_probs_dropout_prob": 0.0, "drop_path_rate": 0.0,
            "hidden_act": "gelu", "hidden_dropout_prob": 0.0, "hidden_size": hidden, "image_size": 518,
            "initializer_range": 0.02, "layer_norm_eps": 1e-06, "layerscale_value": 1.0, "mlp_ratio": 4,
            "model_type": "dinov2", "num_attention_heads": heads, "num_channels": 3, "num_hidden_layers": layers,
            "patch_size": 14, "qkv_bias": True, "torch_dtype": "float32", "transformers_version": "4.31.0.dev0",
            "use_swiglu_ffn": False}
    source = HfFolder(location=f"facebook/dinov2-{size}", label=f"facebook/dinov2-{size}", folder=tmp_path)
    assert vit_config_from_dinov2(transformers_config(data, source), source="config.json") == VIT_CONFIGS[ours]


def test_hub_resnet50_config_is_our_resnet50(tmp_path: Path) -> None:
    """microsoft/resnet-50's config.json predates `downsample_in_bottleneck`: transformers' default fills it."""
    data = {"architectures": ["ResNetForImageClassification"], "depths": [3, 4, 6, 3],
            "downsample_in_first_stage": False, "embedding_size": 64, "hidden_act": "relu",
            "hidden_sizes": [256, 512, 1024, 2048], "layer_type": "bottleneck", "model_type": "resnet",
            "num_channels": 3, "torch_dtype": "float32", "transformers_version": "4.18.0.dev0"}
    source = HfFolder(location="microsoft/resnet-50", label="microsoft/resnet-50", folder=tmp_path)
    config = resnet_config_from_hf(transformers_config(data, source), out_layer="layer4", source="config.json")
    assert config == OurResNetConfig()
    basic = {**data, "layer_type": "basic", "hidden_sizes": [64, 128, 256, 512], "depths": [2, 2, 2, 2]}
    with pytest.raises(CheckpointError, match=r"config\.json: layer_type='basic'"):
        resnet_config_from_hf(transformers_config(basic, source), out_layer="layer4", source="config.json")
