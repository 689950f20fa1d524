"""SLIC superpixels: the scikit-image reference (SLidR's settings) and a coarse-to-fine fast path.

Reference (`slic_reference`): `skimage.segmentation.slic` on the full image with SLidR's parameters
(n_segments=150, compactness=6, sigma=3.0, start_label=0), relabelled to contiguous ids. On a
1600x900 nuScenes image it takes about 1.5 s on one core, which is why SLidR's script "takes hours".

Fast path (`slic_fast`), three steps, on the image padded (last row and column repeated) to a whole
number of coarse cells, so every grid nests exactly in the next:
  1. shrink the image by `downscale` (area averaging: to half size, then from there) and run the same
     skimage SLIC there, with sigma divided by the factor so the smoothing covers the same part of
     the scene, but with the connectivity step of `slic_connect` instead of skimage's: on a coarse
     image a superpixel is a dozen pixels wide, texture or noise leaves its label in small pieces,
     and skimage's chained merges then collapse the whole image into one segment (1600x900 JPEG
     noise: 1 segment against the reference's 79; now 73);
  2. upsample the labels (nearest neighbour): each boundary now sits on the coarse grid, often a cell
     or two from where full-resolution SLIC would put it;
  3. refine (`slic_refine`): every pixel of a cell with another label within `refine_reach` cells
     is reassigned, among the nearby labels, to the cluster of least SLIC distance
     D = |lab - lab_k|^2 / m^2 + |xy - xy_k|^2 / S^2, with cluster colours and centroids measured
     on the coarse image. The moves are decided on the half-size image (lightly blurred) and its
     labels upsampled, so boundaries sit to two full-resolution pixels; `full_resolution_pass`
     adds a pass over the cells at the half-size labels' boundaries that settles the last pixels
     at full resolution (1.2-1.6x the time). Only band pixels are touched, cell by cell.
On 1600x900 photographs, street renders and blocky scenes this is ~50x faster than the reference
on one core (CPU time) at higher explained variation, boundary recall and ASA than the reference,
with segment counts near its own (`benchmarks/bench_superpixels.py`, figures in
benchmarks/README.md).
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

from superflow.pipeline.superpixels.result import (
    SuperpixelResult,
    check_image,
    result_from_doubled_ids,
    result_from_ids,
    result_from_labels,
)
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


def _padded(image_rgb: np.ndarray, multiple: int) -> np.ndarray:
    """The image with its last row and column repeated up to a multiple of `multiple` pixels, so the
    coarse, half-size and full grids nest exactly (k x k blocks at each step)."""
    height, width = image_rgb.shape[:2]
    bottom, right = -height % multiple, -width % multiple
    if bottom == 0 and right == 0:
        return image_rgb
    return cv2.copyMakeBorder(image_rgb, 0, bottom, 0, right, cv2.BORDER_REPLICATE)


def _coarse_labels(small_rgb: np.ndarray, config: SlicConfig, sigma: float) -> np.ndarray:
    """skimage SLIC followed by the connectivity step that cannot collapse (`slic_connect`)."""
    return enforce_connectivity(_run_skimage(small_rgb, config, sigma, connect=False), config.n_segments)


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
        return result_from_labels(_coarse_labels(image_rgb, config.slic, config.slic.sigma))
    half_pass = config.refine and config.half_resolution_pass and factor >= 4
    factor -= factor % 2 if half_pass else 0  # the half-size image must be a whole number of cells
    image = _padded(image_rgb, factor)
    full = image.shape[:2]
    # Area averaging over whole blocks: the half-size image, then the coarse one from it.
    half = cv2.resize(image, (full[1] // 2, full[0] // 2), interpolation=cv2.INTER_AREA) if half_pass else image
    scale = factor // 2 if half_pass else factor
    small = cv2.resize(half, (half.shape[1] // scale, half.shape[0] // scale), interpolation=cv2.INTER_AREA)
    # The same blur in scene terms: sigma shrinks with the image.
    coarse = _coarse_labels(small, config.slic, config.slic.sigma / factor)
    n = int(coarse.max()) + 1  # coarse ids are 0..n-1; upsampling and refinement only pick among them
    if not config.refine:
        labels = cv2.resize(coarse, (full[1], full[0]), interpolation=cv2.INTER_NEAREST_EXACT)
        return result_from_ids(np.ascontiguousarray(labels[:height, :width]), n)
    refine = partial(
        refine_labels,
        centres=cluster_centres(small, coarse, full),
        full_size=full,
        step=math.sqrt(height * width / config.slic.n_segments),
        compactness=config.slic.compactness,
    )
    if half_pass and config.full_resolution_pass:
        # The long moves (reach cells of `factor` pixels) are decided on the half-size image, where
        # the band holds a quarter of the pixels; full resolution then only settles the last pixels.
        labels = refine(half, coarse, reach=config.refine_reach)
        labels = refine(smooth(image, config.refine_sigma), labels, reach=1)
    elif half_pass:
        # The last pass is the half-size one, on the same blur in scene terms; each of its labels
        # then covers a 2 x 2 block of full-resolution pixels.
        labels = refine(smooth(half, config.refine_sigma / 2), coarse, reach=config.refine_reach)
        return result_from_doubled_ids(labels, n, (height, width))
    else:
        labels = refine(smooth(image, config.refine_sigma), coarse, reach=config.refine_reach)
    # The padding goes; a contiguous copy makes the counts and the stage's narrowing single passes.
    return result_from_ids(np.ascontiguousarray(labels[:height, :width]), n)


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
