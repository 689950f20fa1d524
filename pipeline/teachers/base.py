"""The teacher contract: a frozen 2D network that maps normalised images to a grid of feature vectors.

A teacher is anything with a `name`, a `feature_dim` E, a `stride`, an `input_size` (H, W), a
`preprocess` that turns one uint8 RGB image into its normalised input tensor, and a call that maps a
batch of such tensors (B, 3, H, W) to feature maps (B, E, H/stride, W/stride). The torch backends share
`TorchTeacher`; the ONNX backend implements the same Protocol on onnxruntime.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np
import torch
from torch import nn

from superflow.pipeline.base.errors import CheckpointError, FeatureError
from superflow.pipeline.base.probe import probe_image

logger = logging.getLogger(__name__)

# ImageNet statistics (RGB, on [0, 1] pixels): what DINOv2, torchvision and MoCo were trained with.
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)


@runtime_checkable
class Teacher(Protocol):
    """A frozen 2D feature extractor. See the module docstring for the contract."""

    @property
    def name(self) -> str: ...

    @property
    def feature_dim(self) -> int: ...

    @property
    def stride(self) -> int: ...

    @property
    def input_size(self) -> tuple[int, int]: ...

    def preprocess(self, image_rgb: np.ndarray) -> torch.Tensor:
        """(H0, W0, 3) uint8 RGB -> (3, H, W) float32, resized to `input_size` and normalised."""
        ...

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float32 normalised -> (B, E, H / stride, W / stride) float32."""
        ...


def imagenet_preprocess(image_rgb: np.ndarray, input_size: tuple[int, int]) -> torch.Tensor:
    """Resize one RGB image to `input_size` and normalise it with the ImageNet mean and std.

    Args:
        image_rgb: (H0, W0, 3) uint8, RGB channel order.
        input_size: (H, W) of the network input.

    Returns:
        (3, H, W) float32 CPU tensor. The aspect ratio is not kept (1600x900 -> 448x224 stretches), which
        is harmless here: the feature grid still spans the whole image, and pooling maps it back onto the
        full-resolution segment map with the same stretch (see docs/FEATURES.md).
    """
    if not isinstance(image_rgb, np.ndarray) or image_rgb.ndim != 3 or image_rgb.shape[2] != 3:
        shape = getattr(image_rgb, "shape", None)
        raise FeatureError(f"preprocess expects an (H, W, 3) RGB array, got shape {shape}")
    if image_rgb.dtype != np.uint8:
        raise FeatureError(f"preprocess expects uint8 pixels, got {image_rgb.dtype}; decode images as uint8 RGB")
    height, width = input_size
    src_h, src_w = image_rgb.shape[:2]
    # INTER_AREA anti-aliases when shrinking (as PIL/torchvision resizes do); it is not meant for enlarging.
    shrinking = height <= src_h and width <= src_w
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_CUBIC
    resized = cv2.resize(image_rgb, (width, height), interpolation=interpolation)
    pixels = resized.astype(np.float32) / 255.0
    pixels = (pixels - np.asarray(IMAGENET_MEAN, np.float32)) / np.asarray(IMAGENET_STD, np.float32)
    return torch.from_numpy(np.ascontiguousarray(pixels.transpose(2, 0, 1)))


def check_images(images: torch.Tensor, input_size: tuple[int, int], teacher_name: str) -> None:
    """Raise FeatureError unless `images` is a (B, 3, H, W) float32 batch with (H, W) == input_size."""
    if not isinstance(images, torch.Tensor) or images.ndim != 4 or images.shape[1] != 3:
        raise FeatureError(f"{teacher_name}: expected images (B, 3, H, W), got {getattr(images, 'shape', None)}")
    if images.dtype != torch.float32:
        raise FeatureError(f"{teacher_name}: expected float32 images, got {images.dtype}; use teacher.preprocess")
    if tuple(images.shape[2:]) != tuple(input_size):
        raise FeatureError(
            f"{teacher_name}: expected images of size {tuple(input_size)}, got {tuple(images.shape[2:])}; "
            "resize with teacher.preprocess or build the teacher with another input_size"
        )


@dataclass(frozen=True)
class TorchTeacher:
    """A frozen torch module behind the Teacher Protocol.

    `module` maps (B, 3, H, W) to (B, E, h, w); it is put in eval mode with gradients off. Outputs stay on
    `device`; the caller moves them to the CPU when it stores them.
    """

    name: str
    module: nn.Module
    feature_dim: int
    stride: int
    input_size: tuple[int, int]
    device: str = "cpu"

    def __post_init__(self) -> None:
        height, width = self.input_size
        if height % self.stride or width % self.stride:
            raise FeatureError(
                f"{self.name}: input_size {self.input_size} is not a multiple of the stride {self.stride}"
            )
        self.module.eval().requires_grad_(False).to(self.device)

    @property
    def grid_size(self) -> tuple[int, int]:
        """(h, w) of the output feature map."""
        return self.input_size[0] // self.stride, self.input_size[1] // self.stride

    def preprocess(self, image_rgb: np.ndarray) -> torch.Tensor:
        """(H0, W0, 3) uint8 RGB -> (3, H, W) float32 normalised (ImageNet mean/std)."""
        return imagenet_preprocess(image_rgb, self.input_size)

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float32 normalised -> (B, E, h, w) float32 on `device`."""
        check_images(images, self.input_size, self.name)
        # no_grad rather than inference_mode: inference tensors refuse later in-place use by callers.
        with torch.no_grad():
            features = self.module(images.to(self.device))
        expected = (images.shape[0], self.feature_dim, *self.grid_size)
        if tuple(features.shape) != expected:
            raise FeatureError(f"{self.name}: module returned {tuple(features.shape)}, expected {expected}")
        return features.float()


def check_teacher(teacher: Teacher, source: str) -> None:
    """Refuse a teacher whose features are not numbers: run it once on the probe image
    (`superflow.pipeline.base.probe`) and require finite features that are not all equal.

    A checkpoint of NaN weights, or of weights so large that float32 overflows (1e30), loads and runs:
    it gives NaN or constant (all-zero) features for every image, which only `validate` would notice.

    Raises:
        CheckpointError: naming `source` (the checkpoint) and the fix.
    """
    height, width = teacher.input_size
    with torch.no_grad():
        features = teacher(teacher.preprocess(probe_image(height, width))[None]).float().cpu()
    fix = "the weights are damaged or not a trained network's: copy the released checkpoint again"
    if not bool(torch.isfinite(features).all()):
        bad = int((~torch.isfinite(features)).sum())
        raise CheckpointError(f"teacher {teacher.name} ({source}) gives {bad} NaN or infinite feature values of "
                              f"{features.numel()} on a probe image (NaN weights, or weights too large for float32); {fix}")
    if float(features.std()) == 0.0:
        raise CheckpointError(f"teacher {teacher.name} ({source}) gives one value ({float(features.flatten()[0]):g}) "
                              f"for every feature of a probe image; {fix}")
