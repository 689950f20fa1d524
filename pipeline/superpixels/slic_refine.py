"""Boundary refinement of coarse SLIC labels at a finer resolution (step 3 of `slic.slic_fast`).

A coarse label map assigns whole cells (blocks of fine pixels). Every fine pixel of a cell whose
(2 reach + 1)^2 cell neighbourhood holds another label may change its label: it takes, among its own
cell's label and up to two other labels of that neighbourhood, the cluster of least SLIC distance
D = |lab - lab_k|^2 / m^2 + |xy - xy_k|^2 / S^2 (m = compactness, S = the grid step in full-resolution
pixels). Pixels of cells with a single label around them keep it. Cluster colours and centroids come
from the coarse SLIC result and stay fixed, so one pass costs a few vector operations per band pixel.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# OpenCV's 8-bit Lab stores L * 255 / 100, a + 128, b + 128; these undo that scaling.
_LAB8_SCALE = np.array([100.0 / 255.0, 1.0, 1.0], dtype=np.float32)
_LAB8_OFFSET = np.array([0.0, -128.0, -128.0], dtype=np.float32)


def lab_from_rgb8(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N, 3) float32 CIE Lab (L in 0..100), through OpenCV's 8-bit lookup
    tables, which are several times faster than its float conversion (quantised to ~0.4 L units)."""
    lab8 = cv2.cvtColor(np.ascontiguousarray(rgb).reshape(1, -1, 3), cv2.COLOR_RGB2Lab).reshape(-1, 3)
    return lab8.astype(np.float32) * _LAB8_SCALE + _LAB8_OFFSET


def smooth(image_rgb: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur truncated at 2 sigma (OpenCV's default 3 sigma costs more for no visible gain)."""
    if sigma <= 0:
        return image_rgb
    size = 2 * math.ceil(2 * sigma) + 1
    return cv2.GaussianBlur(image_rgb, (size, size), sigma)


def cluster_centres(small_rgb: np.ndarray, labels: np.ndarray, full_size: tuple[int, int]) -> np.ndarray:
    """Per-cluster mean Lab colour on the coarse image and centroid in full-resolution pixels.

    Args:
        small_rgb: (h, w, 3) uint8 coarse image.
        labels: (h, w) int32 coarse labels 0..n-1.
        full_size: (H, W) of the full image.

    Returns:
        (n, 5) float32 [L, a, b, row, col].
    """
    n = int(labels.max()) + 1
    lab = lab_from_rgb8(small_rgb.reshape(-1, 3))
    flat = labels.ravel()
    count = np.maximum(np.bincount(flat, minlength=n), 1).astype(np.float64)
    rows, cols = np.indices(labels.shape, dtype=np.float64)
    centres = np.empty((n, 5), dtype=np.float64)
    for channel in range(3):
        centres[:, channel] = np.bincount(flat, weights=lab[:, channel], minlength=n) / count
    for axis, grid in ((0, rows), (1, cols)):
        scale = full_size[axis] / labels.shape[axis]
        centres[:, 3 + axis] = (np.bincount(flat, weights=grid.ravel(), minlength=n) / count + 0.5) * scale - 0.5
    return centres.astype(np.float32)


def _cell_index(fine: int, cells: int) -> np.ndarray:
    """(fine,) int64 cell of each fine row (or column): floor((i + 0.5) * cells / fine), the cell
    that OpenCV's INTER_NEAREST_EXACT samples."""
    centres = (np.arange(fine, dtype=np.float64) + 0.5) * (cells / fine)
    return np.minimum(centres.astype(np.int64), cells - 1)


def band_cells(cells: np.ndarray, reach: int) -> np.ndarray:
    """(h, w) bool: cells whose (2 reach + 1)^2 neighbourhood holds another label. Labels below 2^24
    are exact in float32, so OpenCV's min and max filters find them in two passes."""
    values = cells.astype(np.float32)
    kernel = np.ones((2 * reach + 1, 2 * reach + 1), dtype=np.uint8)
    return cv2.dilate(values, kernel, borderType=cv2.BORDER_REPLICATE) != cv2.erode(
        values, kernel, borderType=cv2.BORDER_REPLICATE
    )


def cell_candidates(cells: np.ndarray, index: np.ndarray, reach: int) -> np.ndarray:
    """(3, len(index)) int32 labels the pixels of the cells at flat `index` may take: their own, then
    up to two other labels of the (2 reach + 1)^2 neighbourhood (repeated when fewer exist; all equal
    where none differ). Three covers a junction of three superpixels."""
    h, w = cells.shape
    side = 2 * reach + 1
    padded = np.pad(cells, reach, mode="edge").ravel()
    rows, cols = np.divmod(index, w)
    corner = rows * (w + 2 * reach) + cols  # top-left of the window in the padded grid
    offsets = (np.arange(side)[:, None] * (w + 2 * reach) + np.arange(side)[None, :]).ravel()
    around = padded[corner[None, :] + offsets[:, None]]
    own = cells.ravel()[index]
    columns = np.arange(index.size)
    differs = around != own
    first = around[differs.argmax(axis=0), columns]  # equals `own` where nothing differs
    differs &= around != first
    second = np.where(differs.any(axis=0), around[differs.argmax(axis=0), columns], first)
    return np.stack([own, first, second])


def _pair_planes(centres: np.ndarray, candidates: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(12, c) float32 planes, two per cell (one per other candidate k), such that for a pixel's
    raw feature r = [L8, a8, b8, row, col, -1] (OpenCV 8-bit Lab, full-resolution coordinates) the
    dot product equals D_own - D_k (positive: k is nearer).

    With scaled features F = s * f and centres C = s * c the SLIC distance is |F - C|^2, so
    |F - C_o|^2 - |F - C_k|^2 = 2 (C_k - C_o) . F - (|C_k|^2 - |C_o|^2); the 8-bit Lab scale and
    offset (f = g * r + o) fold into weights and bias, leaving one dot product per pixel and k.

    Args:
        centres: (n, 5) float32 cluster [L, a, b, row, col] in real units.
        candidates: (3, c) labels of c cells from `cell_candidates`.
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
        planes[slot - 1, :5] = (weight * (scale * gain)).T
        planes[slot - 1, 5] = norm[candidates[slot]] - norm[candidates[0]] - weight @ (scale * offset)
    return planes.reshape(12, -1)


def _band_pixels(
    band_index: np.ndarray, cell_shape: tuple[int, int], fine_shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fine pixels of the band cells: (rows, cols, position of the pixel's cell in `band_index`).

    When the fine size is an exact multiple of the grid, each cell is a k x k block and the pixels
    follow by arithmetic; otherwise the band is upsampled like the labels and searched."""
    (h, w), (fine_h, fine_w) = cell_shape, fine_shape
    if fine_h % h == 0 and fine_w % w == 0 and fine_h // h == fine_w // w:
        k = fine_h // h
        rows, cols = np.divmod(band_index, w)
        dy, dx = np.divmod(np.arange(k * k), k)
        ys = (rows[:, None] * k + dy[None, :]).ravel()
        xs = (cols[:, None] * k + dx[None, :]).ravel()
        return ys, xs, np.repeat(np.arange(band_index.size), k * k)
    return _band_pixels_by_search(band_index, cell_shape, fine_shape)


def _band_pixels_by_search(
    band_index: np.ndarray, cell_shape: tuple[int, int], fine_shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_band_pixels` for any grid: upsample the band mask like the labels and list its pixels."""
    (h, w), (fine_h, fine_w) = cell_shape, fine_shape
    band = np.zeros(h * w, dtype=np.uint8)
    band[band_index] = 1
    fine = cv2.resize(band.reshape(h, w), (fine_w, fine_h), interpolation=cv2.INTER_NEAREST_EXACT)
    ys, xs = np.divmod(np.flatnonzero(fine), fine_w)
    slot = np.zeros(h * w, dtype=np.int64)
    slot[band_index] = np.arange(band_index.size)
    return ys, xs, slot[_cell_index(fine_h, h)[ys] * w + _cell_index(fine_w, w)[xs]]


def _gather_pixels(image_rgb: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(1, N, 3) uint8 pixels at flat indices; a 3-byte void view gathers whole pixels at once."""
    pixels = np.ascontiguousarray(image_rgb).reshape(-1).view("V3")[flat]
    return pixels.view(np.uint8).reshape(1, -1, 3)


def refine_labels(
    fine_rgb: np.ndarray,
    cells: np.ndarray,
    centres: np.ndarray,
    *,
    full_size: tuple[int, int],
    step: float,
    compactness: float,
    reach: int,
) -> np.ndarray:
    """Labels at the fine image's resolution from labels on a coarser grid of cells.

    Args:
        fine_rgb: (Hf, Wf, 3) uint8 image at the resolution to refine to.
        cells: (h, w) int32 labels of the coarser grid (h <= Hf, w <= Wf).
        centres: (n, 5) float32 [L, a, b, row, col] from `cluster_centres` (full-resolution units).
        full_size: (H, W) of the full image, the unit of `centres` and `step`.
        step: S, the SLIC grid step in full-resolution pixels.
        compactness: m.
        reach: how many cells away a boundary may move.

    Returns:
        (Hf, Wf) int32 labels.
    """
    fine_h, fine_w = fine_rgb.shape[:2]
    h, w = cells.shape
    # INTER_NEAREST_EXACT samples the same cell as _cell_index.
    labels = cv2.resize(cells, (fine_w, fine_h), interpolation=cv2.INTER_NEAREST_EXACT)
    band_index = np.flatnonzero(band_cells(cells, reach))
    if band_index.size == 0:
        return labels
    ys, xs, cell = _band_pixels(band_index, (h, w), (fine_h, fine_w))
    flat = ys * fine_w + xs
    # Candidates and planes only for band cells; `cell` indexes them.
    candidates = cell_candidates(cells, band_index, reach)
    scale = np.array([1.0 / compactness] * 3 + [1.0 / step] * 2, dtype=np.float32)
    planes = _pair_planes(centres, candidates, scale)

    feats = np.empty((6, flat.size), dtype=np.float32)
    feats[:3] = cv2.cvtColor(_gather_pixels(fine_rgb, flat), cv2.COLOR_RGB2Lab)[0].T
    # Fine pixel centres in full-resolution coordinates, the frame of the centroids.
    row_scale, col_scale = full_size[0] / fine_h, full_size[1] / fine_w
    feats[3] = (ys + 0.5) * row_scale - 0.5
    feats[4] = (xs + 0.5) * col_scale - 0.5
    feats[5] = -1.0
    # Feature-major layout: the 6-term dot products reduce over a short leading axis of long rows.
    products = np.take(planes, cell, axis=1).reshape(2, 6, -1)
    products *= feats
    gain = products.sum(axis=1)  # (2, N): D_own - D_k for the two other candidates
    choice = np.where(gain[1] > gain[0], 2, 1)
    choice[np.maximum(gain[0], gain[1]) <= 0] = 0
    labels.reshape(-1)[flat] = candidates[choice, cell]
    return labels
