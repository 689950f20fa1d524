"""SLIC superpixels: the scikit-image reference (SLidR's settings) and a coarse-to-fine fast path.

Reference (`slic_reference`): `skimage.segmentation.slic` on the full image with SLidR's parameters
(n_segments=150, compactness=6, sigma=3.0, start_label=0), relabelled to contiguous ids. On a
1600x900 nuScenes image it takes about 1.5 s on one core, which is why SLidR's script "takes hours".

Fast path (`slic_fast`), three steps:
  1. shrink the image by `downscale` (area averaging) and run the same skimage SLIC there, with sigma
     divided by the factor so the smoothing covers the same part of the scene;
  2. upsample the labels (nearest neighbour), which places every boundary within one coarse cell of
     where full-resolution SLIC would put it;
  3. refine at full resolution: every pixel of a coarse cell that touches another label is reassigned,
     among the labels of its own and its 4 neighbouring cells, to the cluster of least SLIC distance
     D = |lab - lab_k|^2 / m^2 + |xy - xy_k|^2 / S^2 (m = compactness, S = grid step at full
     resolution), with cluster colours and centroids measured on the coarse image. Only those band
     pixels are touched, so the cost is a fraction of a full-resolution pass.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from skimage.segmentation import slic as _skimage_slic

from superflow.pipeline.errors import SuperpixelError
from superflow.pipeline.superpixels.result import SuperpixelResult, check_image, result_from_labels

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SlicConfig:
    """SLIC parameters; defaults are SLidR's (`superpixel_segmenter.py`, full image).

    Attributes:
        n_segments: approximate number of superpixels per image (skimage keeps fewer after its grid
            rounding and connectivity step: about 80 on a 1600x900 image).
        compactness: m, the weight of space against Lab colour (higher is squarer).
        sigma: Gaussian smoothing in pixels of the full image, applied before clustering.
        max_num_iter: k-means iterations.
    """

    n_segments: int = 150
    compactness: float = 6.0
    sigma: float = 3.0
    max_num_iter: int = 10

    def __post_init__(self) -> None:
        if self.n_segments < 1 or self.max_num_iter < 1:
            raise SuperpixelError(f"n_segments and max_num_iter must be >= 1, got {self}")
        if self.compactness <= 0 or self.sigma < 0:
            raise SuperpixelError(f"compactness must be > 0 and sigma >= 0, got {self}")


@dataclass(frozen=True)
class FastSlicConfig:
    """The coarse-to-fine fast path.

    Attributes:
        slic: the SLIC parameters, given at full resolution as for the reference.
        downscale: integer shrink factor of step 1 (1 runs the reference at full resolution). 6 keeps
            thin structures (poles ~6 px wide) visible to the coarse SLIC; at 8 boundary recall falls
            to the reference's level on the synthetic cameras, at 4 the speed-up halves.
        min_coarse_step: smallest grid step (pixels between seeds) allowed on the coarse image; on
            small images the factor drops so that SLIC still sees each superpixel as a patch of at
            least this width (1600x900 with 150 segments has a 98 px step: factors up to 12 pass).
        refine: whether step 3 runs (False leaves the blocky upsampled labels).
        refine_sigma: Gaussian smoothing (pixels) of the full image for the refinement colours; a
            little smoothing keeps sensor noise from flipping single pixels along boundaries
            (without it the boundary density doubles and boundary recall is inflated).
    """

    slic: SlicConfig = SlicConfig()
    downscale: int = 6
    min_coarse_step: float = 8.0
    refine: bool = True
    refine_sigma: float = 1.0

    def __post_init__(self) -> None:
        if self.downscale < 1:
            raise SuperpixelError(f"downscale must be an integer >= 1, got {self.downscale}")
        if self.min_coarse_step <= 0 or self.refine_sigma < 0:
            raise SuperpixelError(f"min_coarse_step must be > 0 and refine_sigma >= 0, got {self}")


def effective_downscale(height: int, width: int, config: FastSlicConfig) -> int:
    """The shrink factor actually used for an image of this size (see `min_coarse_step`)."""
    step = math.sqrt(height * width / config.slic.n_segments)
    return max(1, min(config.downscale, int(step // config.min_coarse_step)))


def _run_skimage(image_rgb: np.ndarray, config: SlicConfig, sigma: float) -> np.ndarray:
    """skimage SLIC, (H, W) int64 labels starting at 0."""
    return _skimage_slic(
        image_rgb,
        n_segments=config.n_segments,
        compactness=config.compactness,
        sigma=sigma,
        max_num_iter=config.max_num_iter,
        start_label=0,
        channel_axis=-1,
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


def _cell_index(full: int, coarse: int) -> np.ndarray:
    """(full,) int64 index of the coarse cell holding each full-resolution row (or column)."""
    centres = (np.arange(full, dtype=np.float64) + 0.5) * (coarse / full)
    return np.minimum(centres.astype(np.int64), coarse - 1)


# OpenCV's 8-bit Lab stores L * 255 / 100, a + 128, b + 128; this undoes that scaling.
_LAB8_SCALE = np.array([100.0 / 255.0, 1.0, 1.0], dtype=np.float32)
_LAB8_OFFSET = np.array([0.0, -128.0, -128.0], dtype=np.float32)


def _lab_from_rgb8(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N, 3) float32 CIE Lab (L in 0..100), through OpenCV's 8-bit lookup
    tables, which are several times faster than its float conversion (quantised to ~0.4 L units)."""
    lab8 = cv2.cvtColor(np.ascontiguousarray(rgb).reshape(1, -1, 3), cv2.COLOR_RGB2Lab).reshape(-1, 3)
    return lab8.astype(np.float32) * _LAB8_SCALE + _LAB8_OFFSET


def _smooth(image_rgb: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur truncated at 2 sigma (OpenCV's default 3 sigma costs more for no visible gain)."""
    if sigma <= 0:
        return image_rgb
    size = 2 * math.ceil(2 * sigma) + 1
    return cv2.GaussianBlur(image_rgb, (size, size), sigma)


def _gather_pixels(image_rgb: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(1, N, 3) uint8 pixels at flat indices; a 3-byte void view gathers whole pixels at once."""
    pixels = np.ascontiguousarray(image_rgb).reshape(-1).view("V3")[flat]
    return pixels.view(np.uint8).reshape(1, -1, 3)


def _cluster_stats(small_rgb: np.ndarray, labels: np.ndarray, n: int, scale: tuple[float, float]) -> np.ndarray:
    """(n, 5) float32 per-cluster [L, a, b, row, col]: mean Lab colour on the coarse image and the
    centroid mapped to full-resolution pixel coordinates (scale = full/coarse per axis)."""
    lab = _lab_from_rgb8(small_rgb.reshape(-1, 3))
    flat = labels.ravel()
    count = np.maximum(np.bincount(flat, minlength=n), 1).astype(np.float64)
    rows, cols = np.indices(labels.shape, dtype=np.float64)
    stats = np.empty((n, 5), dtype=np.float64)
    for channel in range(3):
        stats[:, channel] = np.bincount(flat, weights=lab[:, channel], minlength=n) / count
    stats[:, 3] = (np.bincount(flat, weights=rows.ravel(), minlength=n) / count + 0.5) * scale[0] - 0.5
    stats[:, 4] = (np.bincount(flat, weights=cols.ravel(), minlength=n) / count + 0.5) * scale[1] - 0.5
    return stats.astype(np.float32)


def _touching_cells(labels: np.ndarray) -> np.ndarray:
    """(h, w) bool: coarse cells with a 4-neighbour of another label."""
    touch = np.zeros(labels.shape, dtype=bool)
    horizontal = labels[:, :-1] != labels[:, 1:]
    vertical = labels[:-1, :] != labels[1:, :]
    touch[:, :-1] |= horizontal
    touch[:, 1:] |= horizontal
    touch[:-1, :] |= vertical
    touch[1:, :] |= vertical
    return touch


def _cell_candidates(coarse: np.ndarray) -> np.ndarray:
    """(3, h*w) int32 labels a cell's pixels may take: its own, then up to two other labels of its
    3x3 neighbourhood (repeated when fewer exist). Three covers a junction of three superpixels."""
    h, w = coarse.shape
    padded = np.pad(coarse, 1, mode="edge")
    around = np.stack([padded[dy : dy + h, dx : dx + w].ravel() for dy in range(3) for dx in range(3)])
    own = coarse.ravel()
    cols = np.arange(own.size)
    differs = around != own
    first = around[differs.argmax(axis=0), cols]  # equals `own` where nothing differs
    differs &= around != first
    second = np.where(differs.any(axis=0), around[differs.argmax(axis=0), cols], first)
    return np.stack([own, first, second])


def _pair_planes(centres: np.ndarray, candidates: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(2, 6, h*w) float32 planes, one per cell and other candidate k, such that for a pixel's raw
    feature r = [L8, a8, b8, row, col, -1] (OpenCV 8-bit Lab, pixel coordinates) the dot product
    equals D_own - D_k, the SLIC distance to its own cluster minus that to k (positive: k is nearer).

    With scaled features F = s * f and centres C = s * c the SLIC distance is |F - C|^2, so
    |F - C_o|^2 - |F - C_k|^2 = 2 (C_k - C_o) . F - (|C_k|^2 - |C_o|^2); the 8-bit Lab scale and
    offset (f = g * r + o) fold into the weights and bias so the per-pixel work is one dot product.

    Args:
        centres: (n, 5) float32 cluster [L, a, b, row, col] in real units.
        candidates: (3, h*w) labels from `_cell_candidates`.
        scale: (5,) s = [1/m, 1/m, 1/m, 1/S, 1/S].
    """
    gain = np.concatenate([_LAB8_SCALE, [1.0, 1.0]]).astype(np.float32)
    offset = np.concatenate([_LAB8_OFFSET, [0.0, 0.0]]).astype(np.float32)
    scaled = centres * scale
    norm = (scaled * scaled).sum(axis=1)
    own = scaled[candidates[0]]
    planes = np.empty((2, 6, candidates.shape[1]), dtype=np.float32)
    for slot in (1, 2):
        weight = 2.0 * (scaled[candidates[slot]] - own)
        bias = norm[candidates[slot]] - norm[candidates[0]]
        planes[slot - 1, :5] = (weight * (scale * gain)).T
        planes[slot - 1, 5] = bias - weight @ (scale * offset)
    return planes


def _refine(image_rgb: np.ndarray, small_rgb: np.ndarray, coarse: np.ndarray, config: FastSlicConfig) -> np.ndarray:
    """Step 3: full-resolution (H, W) int32 labels from coarse (h, w) int32 labels (module docstring)."""
    height, width = image_rgb.shape[:2]
    h, w = coarse.shape
    n = int(coarse.max()) + 1
    # INTER_NEAREST_EXACT samples cell floor((x + 0.5) * w / W), the same cell as _cell_index.
    labels = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    band = cv2.resize(_touching_cells(coarse).view(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    flat = np.flatnonzero(band)
    if flat.size == 0:
        return labels
    step = math.sqrt(height * width / config.slic.n_segments)
    scale = np.array([1.0 / config.slic.compactness] * 3 + [1.0 / step] * 2, dtype=np.float32)
    centres = _cluster_stats(small_rgb, coarse, n, (height / h, width / w))
    candidates = _cell_candidates(coarse)
    planes = _pair_planes(centres, candidates, scale).reshape(12, -1)

    ys, xs = np.divmod(flat, width)
    lab8 = cv2.cvtColor(_gather_pixels(_smooth(image_rgb, config.refine_sigma), flat), cv2.COLOR_RGB2Lab)[0]
    feats = np.empty((6, flat.size), dtype=np.float32)
    feats[:3] = lab8.T
    feats[3] = ys
    feats[4] = xs
    feats[5] = -1.0
    cell = _cell_index(height, h)[ys] * w + _cell_index(width, w)[xs]
    # Feature-major layout: the 6-term dot products reduce over a short leading axis of long rows.
    products = np.take(planes, cell, axis=1).reshape(2, 6, -1)
    products *= feats
    gain = products.sum(axis=1)  # (2, N): D_own - D_k for the two other candidates
    choice = np.where(gain[1] > gain[0], 2, 1)
    choice[np.maximum(gain[0], gain[1]) <= 0] = 0
    labels.reshape(-1)[flat] = candidates[choice, cell]
    return labels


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
        return result_from_labels(_run_skimage(image_rgb, config.slic, config.slic.sigma))
    coarse_size = (round(width / factor), round(height / factor))
    small = cv2.resize(image_rgb, coarse_size, interpolation=cv2.INTER_AREA)
    # The same blur in scene terms: sigma shrinks with the image.
    coarse_sigma = config.slic.sigma * coarse_size[0] / width
    coarse = _run_skimage(small, config.slic, coarse_sigma).astype(np.int32)
    if config.refine:
        labels = _refine(image_rgb, small, coarse, config)
    else:
        labels = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    return result_from_labels(labels)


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
