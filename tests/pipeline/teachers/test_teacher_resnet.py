"""ResNet-50 definition: torchvision key layout, MoCo v2 and torchvision checkpoints, output strides."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tests.pipeline.teachers.teacher_helpers import randomise

from superflow.pipeline.base.errors import FeatureError
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights
from superflow.pipeline.teachers.resnet import ResNet, ResNetConfig
from superflow.pipeline.teachers.settings import TeacherConfig

# Written by hand from torchvision models/resnet.py (Bottleneck: conv1 1x1, conv2 3x3 with the stride,
# conv3 1x1 expanding 4x; downsample = Sequential(conv1x1, BatchNorm2d)).
BN64 = {"weight": (64,), "bias": (64,), "running_mean": (64,), "running_var": (64,), "num_batches_tracked": ()}
BN256 = {key: (256,) if shape else () for key, shape in BN64.items()}
LAYER1_0_KEYS = {
    "layer1.0.conv1.weight": (64, 64, 1, 1),
    **{f"layer1.0.bn1.{k}": v for k, v in BN64.items()},
    "layer1.0.conv2.weight": (64, 64, 3, 3),
    **{f"layer1.0.bn2.{k}": v for k, v in BN64.items()},
    "layer1.0.conv3.weight": (256, 64, 1, 1),
    **{f"layer1.0.bn3.{k}": v for k, v in BN256.items()},
    "layer1.0.downsample.0.weight": (256, 64, 1, 1),
    **{f"layer1.0.downsample.1.{k}": v for k, v in BN256.items()},
}
STEM_KEYS = {"conv1.weight": (64, 3, 7, 7), **{f"bn1.{k}": v for k, v in BN64.items()}}


def test_resnet50_keys_match_torchvision() -> None:
    with torch.device("meta"):
        model = ResNet(ResNetConfig())
    shapes = {key: tuple(value.shape) for key, value in model.state_dict().items()}
    assert {k: v for k, v in shapes.items() if k.startswith("layer1.0.")} == LAYER1_0_KEYS
    assert {k: shapes[k] for k in STEM_KEYS} == STEM_KEYS
    assert shapes["layer4.2.conv3.weight"] == (2048, 512, 1, 1)
    assert shapes["layer3.0.conv2.weight"] == (256, 256, 3, 3)
    # torchvision resnet50: 161 parameters (159 without fc) and 3 buffers per each of its 53 BatchNorms.
    assert len(list(model.parameters())) == 159
    assert len(shapes) == 159 + 3 * 53
    assert not any(key.startswith("fc.") for key in shapes)


def _small(out_layer: str = "layer4") -> ResNet:
    return randomise(ResNet(ResNetConfig(layers=(1, 1, 1, 1), out_layer=out_layer)), seed=11)


@pytest.mark.parametrize(
    ("layer", "shape"), [("layer4", (2048, 2, 4)), ("layer3", (1024, 4, 8)), ("layer1", (256, 16, 32))]
)
def test_resnet_output_stride_and_dim(layer: str, shape: tuple[int, int, int]) -> None:
    config = ResNetConfig(layers=(1, 1, 1, 1), out_layer=layer)
    with torch.no_grad():
        out = _small(layer)(torch.zeros(1, 3, 64, 128))
    assert out.shape[1:] == shape
    assert (config.feature_dim, 64 // config.stride, 128 // config.stride) == shape


def test_unknown_out_layer_raises() -> None:
    with pytest.raises(FeatureError, match="layer5"):
        ResNetConfig(out_layer="layer5")


def _moco_file(model: ResNet, path: Path) -> Path:
    """A checkpoint shaped like moco_v2_800ep_pretrain.pth.tar: query and key encoders, queue, MLP head."""
    state = {}
    for key, value in model.state_dict().items():
        state[f"module.encoder_q.{key}"] = value
        state[f"module.encoder_k.{key}"] = torch.zeros_like(value)
    state["module.encoder_q.fc.0.weight"] = torch.zeros(2048, 2048)
    state["module.encoder_q.fc.2.weight"] = torch.zeros(128, 2048)
    state["module.queue"] = torch.zeros(128, 16)
    state["module.queue_ptr"] = torch.zeros(1, dtype=torch.long)
    optimizer = {"param_groups": [{"lr": 0.03}]}
    torch.save({"epoch": 800, "arch": "resnet50", "state_dict": state, "optimizer": optimizer}, path)
    return path


def test_moco_prefix_is_stripped_and_heads_dropped(tmp_path: Path) -> None:
    model = _small()
    fresh = ResNet(ResNetConfig(layers=(1, 1, 1, 1)))
    load_teacher_weights(fresh, _moco_file(model, tmp_path / "moco_v2.pth.tar"), drop_prefixes=("fc.",))
    images = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(12))
    with torch.no_grad():
        torch.testing.assert_close(fresh.eval()(images), model(images), atol=0, rtol=0)


def test_torchvision_file_with_fc_and_without_num_batches_tracked_loads(tmp_path: Path) -> None:
    model = _small()
    # Like resnet50-19c8e357.pth (saved before torch 0.4.1): classifier present, no num_batches_tracked.
    state = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    state.update({"fc.weight": torch.zeros(1000, 2048), "fc.bias": torch.zeros(1000)})
    torch.save(state, tmp_path / "resnet50.pth")
    fresh = ResNet(ResNetConfig(layers=(1, 1, 1, 1)))
    load_teacher_weights(fresh, tmp_path / "resnet50.pth", drop_prefixes=("fc.",))
    images = torch.randn(1, 3, 64, 64, generator=torch.Generator().manual_seed(13))
    with torch.no_grad():
        torch.testing.assert_close(fresh.eval()(images), model(images), atol=0, rtol=0)


def test_catalog_resnet50_from_a_moco_checkpoint(tmp_path: Path) -> None:
    model = randomise(ResNet(ResNetConfig()), seed=14)
    path = _moco_file(model, tmp_path / "moco_v2_800ep_pretrain.pth.tar")
    teacher = build_teacher(TeacherConfig(name="resnet50", checkpoint=str(path), input_size=(64, 96)))
    assert (teacher.name, teacher.feature_dim, teacher.stride) == ("resnet50", 2048, 32)
    images = torch.randn(1, 3, 64, 96, generator=torch.Generator().manual_seed(15))
    features = teacher(images)
    assert features.shape == (1, 2048, 2, 3)
    with torch.no_grad():
        torch.testing.assert_close(features, model(images), atol=0, rtol=0)
