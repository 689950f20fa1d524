"""Tiny torch models with known answers, exported to ONNX for the backend tests.

Every model starts with a 1x1 convolution that undoes the ImageNet normalisation, so channel c of
its output is pixel_c / 255: on pure red, green and blue regions the arg-max channel is the colour.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from superflow.pipeline.superpixels.onnx_backend import IMAGENET_MEAN, IMAGENET_STD

RED, GREEN, BLUE = (255, 0, 0), (0, 255, 0), (0, 0, 255)


def _unnormalise() -> nn.Conv2d:
    conv = nn.Conv2d(3, 3, kernel_size=1)
    with torch.no_grad():
        conv.weight.copy_(torch.diag(torch.tensor(IMAGENET_STD))[:, :, None, None])
        conv.bias.copy_(torch.tensor(IMAGENET_MEAN))
    return conv


class ColourLogits(nn.Module):
    """(a) logits (B, 3, H/pool, W/pool): class 0 red, 1 green, 2 blue."""

    def __init__(self, pool: int = 1) -> None:
        super().__init__()
        self.colour = _unnormalise()
        self.pool = nn.AvgPool2d(pool) if pool > 1 else nn.Identity()

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.pool(self.colour(image))


class ColourEmbeddings(nn.Module):
    """(b) embeddings (B, 4, H/pool, W/pool) = [r, g, b, 0]; classes come from the text rows."""

    def __init__(self, pool: int = 1, dim: int = 4) -> None:
        super().__init__()
        self.inner = ColourLogits(pool)
        self.dim = dim

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        rgb = self.inner(image)
        return torch.cat([rgb, torch.zeros_like(rgb[:, :1]).repeat(1, self.dim - 3, 1, 1)], dim=1)


class ColourLogitsWithInstances(nn.Module):
    """(a) + (c): instance 1 wherever green dominates, 0 elsewhere, at the logits' resolution."""

    def __init__(self, pool: int = 1) -> None:
        super().__init__()
        self.inner = ColourLogits(pool)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.inner(image)
        return logits, (logits[:, 1] > 0.5).to(torch.int64)


class OneChannelInput(nn.Module):
    """Breaks the contract: a grey (B, 1, H, W) input."""

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return image.repeat(1, 3, 1, 1)


def export(
    model: nn.Module,
    path: Path,
    *,
    input_names: tuple[str, ...] = ("image",),
    output_names: tuple[str, ...] = ("logits",),
    channels: int = 3,
    size: tuple[int, int] = (32, 64),
    dynamic: bool = True,
    dynamic_channels: bool = False,
) -> Path:
    """Export with dynamo=False; `dynamic` makes batch, H and W symbolic on input and outputs,
    `dynamic_channels` also the channel axis of 4-D outputs (so only a run can check it)."""
    dummy = torch.zeros(1, channels, *size)
    axes = None
    if dynamic:
        axes = {name: {0: "batch", 2: "height", 3: "width"} for name in input_names}
        for name in output_names:
            axes[name] = {0: "batch", 1: "h", 2: "w"} if name == "instances" else {0: "batch", 2: "h", 3: "w"}
            if dynamic_channels and name != "instances":
                axes[name][1] = "channels"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter is what we want
        torch.onnx.export(
            model.eval(), (dummy,), str(path), input_names=list(input_names), output_names=list(output_names),
            dynamic_axes=axes, dynamo=False, opset_version=17,
        )
    return path


def stripes(height: int = 32, width: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertical stripes on an 8-column grid (scaled with width/64): red, blue, red, blue, then green.

    Returns:
        image (H, W, 3) uint8, class map (H, W) (0 red, 1 green, 2 blue), components (H, W) ids.
    """
    unit = width // 8
    image = np.zeros((height, width, 3), dtype=np.uint8)
    classes = np.ones((height, width), dtype=np.int16)
    components = np.full((height, width), 4, dtype=np.int32)
    for k, colour, cls in ((0, RED, 0), (1, BLUE, 2), (2, RED, 0), (3, BLUE, 2)):
        image[:, k * unit : (k + 1) * unit] = colour
        classes[:, k * unit : (k + 1) * unit] = cls
        components[:, k * unit : (k + 1) * unit] = k
    image[:, 4 * unit :] = GREEN
    return image, classes, components


def blobs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 40x48 green image with one red square and two separate blue squares.

    Returns:
        image (H, W, 3) uint8, class map (H, W), components (H, W): green 0, red 1, blue 2 and 3.
    """
    image = np.zeros((40, 48, 3), dtype=np.uint8)
    image[:] = GREEN
    classes = np.ones((40, 48), dtype=np.int16)
    components = np.zeros((40, 48), dtype=np.int32)
    for (y, x), colour, cls, comp in (((4, 4), RED, 0, 1), ((4, 30), BLUE, 2, 2), ((24, 12), BLUE, 2, 3)):
        image[y : y + 10, x : x + 12] = colour
        classes[y : y + 10, x : x + 12] = cls
        components[y : y + 10, x : x + 12] = comp
    return image, classes, components
