"""ResNet-50 as a frozen teacher, in the torchvision key layout (for MoCo v2 and torchvision weights).

Keys: conv1, bn1, layer{1..4}.N.{conv1,bn1,conv2,bn2,conv3,bn3}, layer{1..4}.0.downsample.{0,1}; the
classifier `fc` is not part of the definition (dropped on load). Bottlenecks stride in the 3x3 conv
(torchvision's "ResNet v1.5", which MoCo also trained). The feature map is the output of `out_layer`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from torch import nn

from superflow.pipeline.base.errors import FeatureError

logger = logging.getLogger(__name__)

EXPANSION = 4
# (output channels, stride w.r.t. the input image) of each stage of a ResNet-50.
STAGE_SHAPES: dict[str, tuple[int, int]] = {
    "layer1": (256, 4),
    "layer2": (512, 8),
    "layer3": (1024, 16),
    "layer4": (2048, 32),
}


@dataclass(frozen=True)
class ResNetConfig:
    """Blocks per stage and the stage whose output is the feature map. (3, 4, 6, 3) is ResNet-50."""

    layers: tuple[int, int, int, int] = (3, 4, 6, 3)
    out_layer: str = "layer4"

    def __post_init__(self) -> None:
        if self.out_layer not in STAGE_SHAPES:
            raise FeatureError(f"unknown ResNet out_layer {self.out_layer!r}; known: {sorted(STAGE_SHAPES)}")

    @property
    def feature_dim(self) -> int:
        return STAGE_SHAPES[self.out_layer][0]

    @property
    def stride(self) -> int:
        return STAGE_SHAPES[self.out_layer][1]


class Bottleneck(nn.Module):
    """1x1 reduce -> 3x3 (carries the stride) -> 1x1 expand, plus the (projected) identity."""

    def __init__(self, in_planes: int, planes: int, stride: int) -> None:
        super().__init__()
        out_planes = planes * EXPANSION
        self.conv1 = nn.Conv2d(in_planes, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out_planes, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_planes != out_planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_planes, out_planes, 1, stride=stride, bias=False), nn.BatchNorm2d(out_planes)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        return self.relu(self.bn3(self.conv3(out)) + identity)


class ResNet(nn.Module):
    """(B, 3, H, W) -> (B, C, H/s, W/s): the output of `config.out_layer` (C, s from STAGE_SHAPES)."""

    def __init__(self, config: ResNetConfig) -> None:
        super().__init__()
        self.config = config
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        in_planes = 64
        for index, (planes, blocks) in enumerate(zip((64, 128, 256, 512), config.layers), start=1):
            stride = 1 if index == 1 else 2
            stage = [Bottleneck(in_planes, planes, stride)]
            in_planes = planes * EXPANSION
            stage += [Bottleneck(in_planes, planes, 1) for _ in range(blocks - 1)]
            self.add_module(f"layer{index}", nn.Sequential(*stage))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        for name in STAGE_SHAPES:
            x = getattr(self, name)(x)
            if name == self.config.out_layer:
                return x
        raise FeatureError(f"out_layer {self.config.out_layer!r} was never reached")  # unreachable by config check
