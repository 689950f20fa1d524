"""Superpixel quality against a ground-truth label map, in pure numpy.

Definitions follow Stutz et al., "Superpixels: an evaluation of the state-of-the-art" (CVIU 2018):

- a *boundary pixel* of a label map is a pixel whose right or lower neighbour has another label
  (one-sided, so a boundary is one pixel thick);
- *boundary recall* (BR) is the fraction of ground-truth boundary pixels that have a superpixel
  boundary pixel within a (2r+1) x (2r+1) window (Chebyshev distance <= r, r = 2 by default);
- *achievable segmentation accuracy* (ASA) gives every superpixel its majority ground-truth label and
  counts the fraction of pixels that are then correct;
- *undersegmentation error* (UE, Neubert and Protzel's variant) sums, over every superpixel S and every
  ground-truth segment G it overlaps, min(|S ∩ G|, |S \\ G|), divided by the number of pixels.

BR and ASA are "higher is better" in [0, 1]; UE is "lower is better" in [0, 1]. Labels may be any
integers; they are compared for equality only.
"""

from __future__ import annotations

import numpy as np

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.result import relabel_contiguous


def boundary_map(labels: np.ndarray) -> np.ndarray:
    """Pixels whose right or lower neighbour carries another label.

    Args:
        labels: (H, W) integer label map.

    Returns:
        (H, W) bool; the last column and row are boundary pixels only through their other neighbour.
    """
    _check_2d("labels", labels)
    edges = np.zeros(labels.shape, dtype=bool)
    edges[:, :-1] |= labels[:, :-1] != labels[:, 1:]
    edges[:-1, :] |= labels[:-1, :] != labels[1:, :]
    return edges


def _dilate_square(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation with a (2r+1) x (2r+1) square, separably (rows then columns)."""
    if radius <= 0:
        return mask.copy()
    rows = mask.copy()
    for shift in range(1, radius + 1):
        rows[:, shift:] |= mask[:, :-shift]
        rows[:, :-shift] |= mask[:, shift:]
    out = rows.copy()
    for shift in range(1, radius + 1):
        out[shift:, :] |= rows[:-shift, :]
        out[:-shift, :] |= rows[shift:, :]
    return out


def boundary_recall(segments: np.ndarray, ground_truth: np.ndarray, *, tolerance: int = 2) -> float:
    """Fraction of ground-truth boundary pixels within `tolerance` px of a superpixel boundary.

    Args:
        segments: (H, W) integer superpixel ids.
        ground_truth: (H, W) integer ground-truth segment ids.
        tolerance: r, the Chebyshev radius in pixels (0 asks for an exact hit).

    Returns:
        BR in [0, 1]; 1.0 when the ground truth has no boundary at all (nothing to recall).
    """
    _check_pair(segments, ground_truth)
    if tolerance < 0:
        raise SuperpixelError(f"tolerance must be >= 0 pixels, got {tolerance}")
    truth = boundary_map(ground_truth)
    n_truth = int(truth.sum())
    if n_truth == 0:
        return 1.0
    near = _dilate_square(boundary_map(segments), tolerance)
    return float((truth & near).sum()) / n_truth


def _contingency(segments: np.ndarray, ground_truth: np.ndarray) -> np.ndarray:
    """(n_superpixels, n_gt) int64 overlap counts |S ∩ G|."""
    sp, n_sp = relabel_contiguous(segments)
    gt, n_gt = relabel_contiguous(ground_truth)
    joint = sp.ravel().astype(np.int64) * n_gt + gt.ravel()
    return np.bincount(joint, minlength=n_sp * n_gt).reshape(n_sp, n_gt)


def achievable_segmentation_accuracy(segments: np.ndarray, ground_truth: np.ndarray) -> float:
    """ASA: fraction of pixels labelled correctly when each superpixel takes its majority GT label.

    Args:
        segments: (H, W) integer superpixel ids.
        ground_truth: (H, W) integer ground-truth segment ids.

    Returns:
        ASA in (0, 1].
    """
    _check_pair(segments, ground_truth)
    overlap = _contingency(segments, ground_truth)
    return float(overlap.max(axis=1).sum()) / segments.size


def undersegmentation_error(segments: np.ndarray, ground_truth: np.ndarray) -> float:
    """UE (Neubert and Protzel): leakage of superpixels across ground-truth segments.

    Args:
        segments: (H, W) integer superpixel ids.
        ground_truth: (H, W) integer ground-truth segment ids.

    Returns:
        UE in [0, 1); 0 when every superpixel lies inside one ground-truth segment.
    """
    _check_pair(segments, ground_truth)
    overlap = _contingency(segments, ground_truth)
    outside = overlap.sum(axis=1, keepdims=True) - overlap
    return float(np.minimum(overlap, outside).sum()) / segments.size


def n_segments(segments: np.ndarray) -> int:
    """Number of distinct superpixel ids in `segments` (any shape)."""
    return int(np.unique(segments).size)


def _check_2d(name: str, labels: np.ndarray) -> None:
    if not isinstance(labels, np.ndarray) or labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise SuperpixelError(f"{name} must be a 2-D integer label map, got {getattr(labels, 'shape', labels)}")
    if labels.size == 0:
        raise SuperpixelError(f"{name} is empty")


def _check_pair(segments: np.ndarray, ground_truth: np.ndarray) -> None:
    _check_2d("segments", segments)
    _check_2d("ground_truth", ground_truth)
    if segments.shape != ground_truth.shape:
        raise SuperpixelError(
            f"segments {segments.shape} and ground truth {ground_truth.shape} must have the same shape"
        )
