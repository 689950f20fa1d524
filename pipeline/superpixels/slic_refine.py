"""Boundary refinement of coarse SLIC labels at a finer resolution (step 3 of `slic.slic_fast`).

A coarse label map assigns whole cells (k x k blocks of fine pixels; the fine image is exactly k times
the grid, `slic_fast` pads it so). Every fine pixel of a cell whose neighbourhood (`window`: the
(2 reach + 1)^2 cells around it, or its four neighbours for reach 1) holds another label may change
its label: it takes, among its own cell's label and up to two other labels of that neighbourhood, the
cluster of least SLIC distance D = |lab - lab_k|^2 / m^2 + |xy - xy_k|^2 / S^2 (m = compactness,
S = the grid step in full-resolution pixels). Pixels of cells with a single label around them keep
it. Cluster colours and centroids come from the coarse SLIC result and stay fixed, so D_own - D_k is
a plane in the pixel's features, one per label pair (`pair_planes`, n^2 of them). The work is done
cell by cell: the pixels of a cell share its planes, so only their colours are gathered (a cell's row
of k pixels at once), and everything else is a pass over long contiguous rows.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from superflow.pipeline.base.errors import SuperpixelError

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


def window(reach: int) -> np.ndarray:
    """The neighbourhood of a cell, as a 0/1 kernel: its 4 neighbours for reach 1 (a cell touching
    another label only at a corner has nothing to gain there), the (2 reach + 1)^2 square beyond."""
    if reach == 1:
        return cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    return np.ones((2 * reach + 1, 2 * reach + 1), dtype=np.uint8)


def window_extremes(cells: np.ndarray, reach: int) -> tuple[np.ndarray, np.ndarray]:
    """(h, w) float32 smallest and largest label of each cell's `window` (labels below 2^24 are
    exact in float32, so OpenCV's min and max filters find them)."""
    values = cells.astype(np.float32)
    kernel = window(reach)
    low = cv2.erode(values, kernel, borderType=cv2.BORDER_REPLICATE)
    return low, cv2.dilate(values, kernel, borderType=cv2.BORDER_REPLICATE)


def band_cells(cells: np.ndarray, reach: int) -> np.ndarray:
    """(h, w) bool: cells whose `window` holds another label."""
    low, high = window_extremes(cells, reach)
    return low != high


def cell_candidates(cells: np.ndarray, index: np.ndarray, reach: int) -> np.ndarray:
    """(3, len(index)) int32 labels the pixels of the cells at flat `index` may take: their own, then
    the first two other labels of their `window` in scan order (repeated when only one exists; all
    equal where none differ). Three covers a junction of three superpixels. One pass per window
    offset over the listed cells."""
    w = cells.shape[1]
    wide = w + 2 * reach
    padded = np.pad(cells, reach, mode="edge").ravel()
    rows, cols = np.divmod(index, w)
    corner = rows * wide + cols  # top-left of the window in the padded grid
    own = cells.ravel()[index]
    first, second = own.copy(), own.copy()
    for dr, dc in zip(*np.nonzero(window(reach))):
        value = padded[corner + (dr * wide + dc)]
        fresh = value != own
        np.copyto(second, value, where=fresh & (first != own) & (second == own) & (value != first))
        np.copyto(first, value, where=fresh & (first == own))
    return np.stack([own, first, np.where(second == own, first, second)])


def pair_planes(centres: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(6, n * n) float32 planes, column o * n + k, such that for a pixel's raw feature
    r = [L8, a8, b8, row, col, 1] (OpenCV 8-bit Lab, full-resolution coordinates) the dot product is
    D_o - D_k (positive: cluster k is nearer than o).

    With scaled features F = s * f and centres C = s * c the SLIC distance is |F - C|^2, so
    |F - C_o|^2 - |F - C_k|^2 = 2 (C_k - C_o) . F - (|C_k|^2 - |C_o|^2); the 8-bit Lab scale and
    offset (f = g * r + o) fold into the weights and the constant.

    Args:
        centres: (n, 5) float32 cluster [L, a, b, row, col] in real units.
        scale: (5,) s = [1/m, 1/m, 1/m, 1/S, 1/S].
    """
    gain = np.concatenate([_LAB8_SCALE, [1.0, 1.0]])
    offset = np.concatenate([_LAB8_OFFSET, [0.0, 0.0]])
    scaled = centres.astype(np.float64) * scale
    norm = (scaled * scaled).sum(axis=1)
    weight = 2.0 * (scaled[None, :, :] - scaled[:, None, :])  # [o, k]
    planes = np.empty((centres.shape[0], centres.shape[0], 6), dtype=np.float64)
    planes[:, :, :5] = weight * (scale * gain)
    planes[:, :, 5] = weight @ (scale * offset) - (norm[None, :] - norm[:, None])
    return np.ascontiguousarray(planes.reshape(-1, 6).T, dtype=np.float32)


def _cell_pixels_lab(fine_rgb: np.ndarray, k: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(3, k k, c) float32 OpenCV 8-bit Lab of the k x k pixels of the cells at (rows, cols).

    A cell's row of k pixels is 3 k contiguous bytes, so one void element each: the gather moves
    k elements per cell instead of k^2 pixels or 3 k^2 bytes."""
    fine_h, fine_w = fine_rgb.shape[:2]
    strips = np.ascontiguousarray(fine_rgb).reshape(fine_h, fine_w // k, 3 * k).view(f"V{3 * k}")[:, :, 0]
    picked = strips[rows[None, :] * k + np.arange(k)[:, None], cols[None, :]]  # (k, c): dy, cell
    lab8 = cv2.cvtColor(picked.view(np.uint8).reshape(1, -1, 3), cv2.COLOR_RGB2Lab)
    # (dy, cell, dx, channel) -> (channel, dy, dx, cell), written in that order by the one cast (order
    # "K" would keep the source's order, and the reshape would then copy the floats again)
    lab = lab8.reshape(k, rows.size, k, 3).transpose(3, 0, 2, 1).astype(np.float32, order="C")
    return lab.reshape(3, k * k, rows.size)


def _block_gains(lab: np.ndarray, planes: np.ndarray, origin: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(s, k k, c) float32 plane . [L8, a8, b8, row, col, 1] for the k x k pixels of c cells, s planes
    per cell; feature-major with the cells innermost, so every step is a pass over long rows.

    Args:
        lab: (3, k k, c) float32 OpenCV 8-bit Lab values of the cells' pixels.
        planes: (6, s, c) each cell's planes.
        origin: (2, c) full-resolution [row, col] each cell's pixel coordinates start from.
        offsets: (2, k k) full-resolution [row, col] of each pixel inside its cell, from the origin.
    """
    constant = planes[3] * origin[0] + planes[4] * origin[1] + planes[5]  # (s, c)
    gain = np.multiply(planes[3][:, None, :], offsets[0][None, :, None])
    gain += planes[4][:, None, :] * offsets[1][None, :, None]
    gain += constant[:, None, :]
    term = np.empty_like(gain)
    for channel in range(3):
        np.multiply(planes[channel][:, None, :], lab[channel][None], out=term)
        gain += term
    return gain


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
        fine_rgb: (k h, k w, 3) uint8 image at the resolution to refine to, an exact multiple k of
            the grid.
        cells: (h, w) int32 labels of the coarser grid.
        centres: (n, 5) float32 [L, a, b, row, col] from `cluster_centres` (full-resolution units).
        full_size: (H, W) of the full image, the unit of `centres` and `step`.
        step: S, the SLIC grid step in full-resolution pixels.
        compactness: m.
        reach: how many cells away a boundary may move.

    Returns:
        (k h, k w) int32 labels.
    """
    (fine_h, fine_w), (h, w) = fine_rgb.shape[:2], cells.shape
    k = fine_h // h
    if fine_h != k * h or fine_w != k * w:
        raise SuperpixelError(f"refine_labels needs the fine image ({fine_w}x{fine_h}) an exact multiple of "
                              f"the {w}x{h} grid; pad the image (slic_fast does)")
    labels = cv2.resize(cells, (fine_w, fine_h), interpolation=cv2.INTER_NEAREST_EXACT)
    low, high = window_extremes(cells, reach)
    index = np.flatnonzero(low != high)
    if index.size == 0:
        return labels
    own, first, second = _candidates(cells, index, low, high, reach).astype(np.int64)
    table = pair_planes(centres, np.array([1.0 / compactness] * 3 + [1.0 / step] * 2))
    scale = (full_size[0] / fine_h, full_size[1] / fine_w)
    # Most band cells see a single other label: they need one plane, not two.
    single = first == second
    for group, others in ((single, first[None]), (~single, np.stack([first, second]))):
        pick = np.flatnonzero(group)
        if pick.size:
            candidates = others[:, pick]
            pairs = own[pick] * centres.shape[0] + candidates
            flat, new = _moves(fine_rgb, index[pick], w, pairs, candidates, table, scale)
            labels.reshape(-1)[flat] = new
    return labels


def _candidates(cells: np.ndarray, index: np.ndarray, low: np.ndarray, high: np.ndarray, reach: int) -> np.ndarray:
    """(3, c) own label and two others per band cell: `cell_candidates` for reach > 1; for reach 1
    (four neighbours) the cheaper smallest and largest label of the window other than the own one,
    the same two unless three labels meet there and the own one is the smallest or largest (then
    the middle one is left out; measured: no change in the benchmarks' quality figures)."""
    if reach > 1:
        return cell_candidates(cells, index, reach)
    own = cells.ravel()[index]
    low, high = low.ravel()[index].astype(np.int32), high.ravel()[index].astype(np.int32)
    return np.stack([own, np.where(low == own, high, low), np.where(high == own, low, high)])


def _moves(
    fine_rgb: np.ndarray, index: np.ndarray, w: int, pairs: np.ndarray, others: np.ndarray,
    table: np.ndarray, scale: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """(flat fine pixel indices, new labels) of the pixels that move, for band cells at flat grid
    `index` (grid width w) with s other candidates `others` (s, c) and their columns `pairs` (s, c)
    in the `pair_planes` table; `scale` = full-resolution pixels per fine pixel (rows, cols)."""
    fine_w = fine_rgb.shape[1]
    k = fine_w // w
    rows, cols = np.divmod(index, w)
    planes = np.stack([row.take(pairs) for row in table])  # (6, s, c)
    origin = np.stack([rows * (k * scale[0]), cols * (k * scale[1])]).astype(np.float32)
    dy, dx = np.divmod(np.arange(k * k), k)
    offsets = np.stack([(dy + 0.5) * scale[0] - 0.5, (dx + 0.5) * scale[1] - 0.5]).astype(np.float32)
    gains = _block_gains(_cell_pixels_lab(fine_rgb, k, rows, cols), planes, origin, offsets)  # (s, k k, c)
    # The larger positive gain wins; where none is positive the pixel keeps its label.
    if others.shape[0] == 1:
        pixel, cell = np.nonzero(gains[0] > 0)
        new = others[0, cell]
    else:
        second = gains[1] > gains[0]
        pixel, cell = np.nonzero(np.where(second, gains[1], gains[0]) > 0)
        new = np.where(second[pixel, cell], others[1, cell], others[0, cell])
    flat = (rows[cell] * k + dy[pixel]) * fine_w + cols[cell] * k + dx[pixel]
    return flat, new.astype(np.int32)
