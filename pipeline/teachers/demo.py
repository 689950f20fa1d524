"""A small random-init CNN teacher, for demos and tests on machines without released weights.

Its features carry no learned knowledge, so its `name` is DEMO_TEACHER_NAME ("demo-random-init") and
the features stage stores that name with every output computed from it: a model pretrained against this
teacher must never be mistaken for a real SuperFlow run. The weights come from a fixed seed through a
private generator, so every machine builds the same network whatever the global RNG state.
"""

from __future__ import annotations

import logging
import math

import torch
from torch import nn

logger = logging.getLogger(__name__)

DEMO_TEACHER_NAME = "demo-random-init"
DEMO_SEED = 20240917
DEMO_CHANNELS: tuple[int, ...] = (3, 16, 32, 64)  # three stride-2 convs: stride 8, 64-d output
DEMO_STRIDE = 2 ** (len(DEMO_CHANNELS) - 1)
DEMO_FEATURE_DIM = DEMO_CHANNELS[-1]


class DemoCNN(nn.Module):
    """(B, 3, H, W) -> (B, 64, H/8, W/8): three 3x3 stride-2 convs with ReLU between them."""

    def __init__(self, seed: int = DEMO_SEED) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        pairs = list(zip(DEMO_CHANNELS[:-1], DEMO_CHANNELS[1:]))
        for index, (c_in, c_out) in enumerate(pairs):
            layers.append(nn.Conv2d(c_in, c_out, 3, stride=2, padding=1))
            if index < len(pairs) - 1:
                layers.append(nn.ReLU())
        self.layers = nn.Sequential(*layers)
        self._init_weights(seed)

    def _init_weights(self, seed: int) -> None:
        generator = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for module in self.layers:
                if isinstance(module, nn.Conv2d):
                    fan_in = module.in_channels * module.kernel_size[0] * module.kernel_size[1]
                    # He-normal keeps activations of a random ReLU net at a usable scale.
                    weight = torch.randn(module.weight.shape, generator=generator) * math.sqrt(2.0 / fan_in)
                    module.weight.copy_(weight)
                    module.bias.copy_(torch.randn(module.bias.shape, generator=generator) * 0.01)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.layers(images)
