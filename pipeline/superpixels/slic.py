"""SLIC superpixels: the scikit-image reference (SLidR's settings) and a coarse-to-fine fast path.

Reference (`slic_reference`): `skimage.segmentation.slic` on the full image with SLidR's parameters
(n_segments=150, compactness=6, sigma=3.0, start_label=0), relabelled to contiguous ids. On a
1600x900 nuScenes image it takes about 1.5 s on one core, which is why SLidR's script "takes hours".

Fast path (`slic_fast`), three steps:
  1. shrink the image by `downscale` (area averaging) and run the same skimage SLIC there, with sigma
     divided by the factor so the smoothing covers the same part of the scene, but with the
     connectivity step of `slic_connect` instead of skimage's: on a coarse image a superpixel is a
     dozen pixels wide, texture or noise leaves its label in small pieces, and skimage's chained
     merges then collapse the whole image into one segment (1600x900 JPEG noise: 1 segment against
     the reference's ~79; now ~89);
  2. upsample the labels (nearest neighbour): each boundary now sits on the coarse grid, often a cell
     or two from where full-resolution SLIC would put it;
  3. refine (`slic_refine`): every pixel of a cell with another label within `refine_reach` cells
     is reassigned, among the nearby labels, to the cluster of least SLIC distance
     D = |lab - lab_k|^2 / m^2 + |xy - xy_k|^2 / S^2, with cluster colours and centroids measured
     on the coarse image. The long moves are decided on a half-size image, then a one-cell pass at
     full resolution settles the last pixels. Only band pixels are touched.
On 1600x900 street scenes this is ~25x faster than the reference on one core at higher boundary
recall and ASA and no denser boundaries (`benchmarks/bench_superpixels.py`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import cv2
import numpy as np
from skimage.segmentation import slic as _skimage_slic

from superflow.pipeline.superpixels.result import SuperpixelResult, check_image, result_from_labels
from superflow.pipeline.superpixels.settings import FastSlicConfig, SlicConfig
from superflow.pipeline.superpixels.slic_connect import enforce_connectivity
from superflow.pipeline.superpixels.slic_refine import cluster_centres, refine_labels, smooth

logger = logging.getLogger(__name__)


def effective_downscale(height: int, width: int, config: FastSlicConfig) -> int:
    """The shrink factor actually used for an image of this size (see `min_coarse_step`)."""
    step = math.sqrt(height * width / config.slic.n_segments)
    return max(1, min(config.downscale, int(step // config.min_coarse_step)))


def _run_skimage(image_rgb: np.ndarray, config: SlicConfig, sigma: float, *, connect: bool = True) -> np.ndarray:
    """skimage SLIC, (H, W) int64 labels starting at 0; `connect=False` skips skimage's
    connectivity step (its labels may then come in several pieces)."""
    return _skimage_slic(
        image_rgb,
        n_segments=config.n_segments,
        compactness=config.compactness,
        sigma=sigma,
        max_num_iter=config.max_num_iter,
        start_label=0,
        channel_axis=-1,
        enforce_connectivity=connect,
    )


def _run_connected(image_rgb: np.ndarray, config: SlicConfig, sigma: float) -> np.ndarray:
    """skimage SLIC followed by the connectivity step that cannot collapse (`slic_connect`)."""
    labels = _run_skimage(image_rgb, config, sigma, connect=False)
    return enforce_connectivity(labels, config.n_segments)


def slic_reference(image_rgb: np.ndarray, config: SlicConfig = SlicConfig()) -> SuperpixelResult:
    """SLidR's superpixels: skimage SLIC on the full image.

    Args:
        image_rgb: (H, W, 3) uint8 RGB.
        config: SLIC parameters.

    Returns:
        Class-agnostic result with contiguous ids.
    """
    check_image(image_rgb)
    return result_from_labels(_run_skimage(image_rgb, config, config.sigma))


def slic_fast(image_rgb: np.ndarray, config: FastSlicConfig = FastSlicConfig()) -> SuperpixelResult:
    """Coarse-to-fine SLIC (see module docstring).

    Args:
        image_rgb: (H, W, 3) uint8 RGB.
        config: fast-path parameters.

    Returns:
        Class-agnostic result with contiguous ids (a refined segment may be split in rare places;
        ids stay contiguous because refinement only picks existing labels, then relabels).
    """
    check_image(image_rgb)
    height, width = image_rgb.shape[:2]
    factor = effective_downscale(height, width, config)
    if factor == 1:
        return result_from_labels(_run_connected(image_rgb, config.slic, config.slic.sigma))
    small = cv2.resize(image_rgb, (round(width / factor), round(height / factor)), interpolation=cv2.INTER_AREA)
    # The same blur in scene terms: sigma shrinks with the image.
    coarse = _run_connected(small, config.slic, config.slic.sigma * small.shape[1] / width)
    if not config.refine:
        return result_from_labels(cv2.resize(coarse, (width, height), interpolation=cv2.INTER_NEAREST_EXACT))
    full = (height, width)
    centres = cluster_centres(small, coarse, full)
    refine = partial(
        refine_labels,
        centres=centres,
        full_size=full,
        step=math.sqrt(height * width / config.slic.n_segments),
        compactness=config.slic.compactness,
    )
    labels = coarse
    if config.half_resolution_pass and factor >= 4:
        # The long moves (reach cells of `factor` pixels) are decided on a half-size image, where
        # the band holds a quarter of the pixels; full resolution then only settles the last pixels.
        half = cv2.resize(image_rgb, (width // 2, height // 2), interpolation=cv2.INTER_AREA)
        labels = refine(half, labels, reach=config.refine_reach)
        return result_from_labels(refine(smooth(image_rgb, config.refine_sigma), labels, reach=1))
    return result_from_labels(refine(smooth(image_rgb, config.refine_sigma), labels, reach=config.refine_reach))


@dataclass(frozen=True)
class SlicBackend:
    """skimage reference SLIC as a `SuperpixelBackend`."""

    config: SlicConfig = SlicConfig()
    name: str = "slic"
    semantic: bool = False

    def __call__(self, image_rgb: np.ndarray) -> SuperpixelResult:
        return slic_reference(image_rgb, self.config)

    def batch(self, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]:
        return [slic_reference(image, self.config) for image in images_rgb]


@dataclass(frozen=True)
class FastSlicBackend:
    """Coarse-to-fine SLIC as a `SuperpixelBackend`."""

    config: FastSlicConfig = FastSlicConfig()
    name: str = "slic_fast"
    semantic: bool = False

    def __call__(self, image_rgb: np.ndarray) -> SuperpixelResult:
        return slic_fast(image_rgb, self.config)

    def batch(self, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]:
        return [slic_fast(image, self.config) for image in images_rgb]
