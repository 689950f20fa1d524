"""Connectivity for SLIC labels that cannot collapse (used by `slic.slic_fast` on the coarse image).

SLIC's k-means leaves a label in several pieces where texture or noise outweighs the spatial term.
scikit-image's own connectivity step (`enforce_connectivity=True`) gives every piece smaller than
half a superpixel the label of the piece scanned just before it, judging each piece by its own size
only. When every piece is small (uniform noise, dense texture, a coarse image where a superpixel is
a dozen pixels wide) the merges chain through the whole image and one segment is left: skimage's
SLIC on a 200x112 noise image returns 1 segment, on the same image at 1600x900 about 76.

Here pieces merge into neighbours and their sizes add up, so a group of small pieces becomes a
segment once it is large enough:
  1. split the labels into 4-connected pieces;
  2. in rounds, every piece smaller than `min_size` merges into the neighbour it shares the longest
     border with, among the neighbours ranked above it (larger, ties by id); ranks only grow along
     a merge, so merges form trees, never cycles; sizes are summed and the next round starts;
  3. stop when no small piece has a neighbour ranked above it (then every piece left is at least
     `min_size` or is the largest piece of its neighbourhood).
Each round is a few vectorised passes over the pixels. Every final segment has at least `min_size`
pixels unless nothing larger touches it, so the count stays between n / 3 and about 2 n for n
superpixels asked, whatever the image.
"""

from __future__ import annotations

import numpy as np
from skimage.measure import label as _connected_pieces

_MAX_ROUNDS = 64


def _border_pairs(pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) piece ids of every 4-neighbour pixel pair that crosses a border, both directions."""
    a = np.concatenate([pieces[:, :-1].ravel(), pieces[:-1, :].ravel()])
    b = np.concatenate([pieces[:, 1:].ravel(), pieces[1:, :].ravel()])
    cross = a != b
    a, b = a[cross], b[cross]
    return np.concatenate([a, b]), np.concatenate([b, a])


def _merge_round(pieces: np.ndarray, n: int, min_size: int) -> tuple[np.ndarray, int, bool]:
    """One round of step 2: (pieces relabelled 0..n'-1, n', whether anything merged)."""
    size = np.bincount(pieces.ravel(), minlength=n)
    src, dst = _border_pairs(pieces)
    # Rank = (size, id); only neighbours ranked above a small piece may take it.
    above = (size[dst] > size[src]) | ((size[dst] == size[src]) & (dst > src))
    keep = above & (size[src] < min_size)
    src, dst = src[keep], dst[keep]
    if src.size == 0:
        return pieces, n, False
    # Longest shared border per small piece: count each (src, dst) pair, take the largest per src.
    pair, length = np.unique(src.astype(np.int64) * n + dst, return_counts=True)
    src, dst = np.divmod(pair, n)
    order = np.lexsort((-length, src))
    first = np.ones(order.size, dtype=bool)
    first[1:] = src[order][1:] != src[order][:-1]
    parent = np.arange(n, dtype=np.int64)
    parent[src[order][first]] = dst[order][first]
    # Pointer jumping: ranks grow along parent links, so the roots are reached in log steps.
    while True:
        grand = parent[parent]
        if np.array_equal(grand, parent):
            break
        parent = grand
    roots, relabelled = np.unique(parent, return_inverse=True)
    return relabelled[pieces].astype(np.int32), int(roots.size), True


def enforce_connectivity(labels: np.ndarray, n_segments: int, min_size_factor: float = 0.5) -> np.ndarray:
    """Connected segments from SLIC labels, without the collapse of skimage's chained merges.

    Args:
        labels: (H, W) integer labels (any ids; pieces of one label need not touch).
        n_segments: the number of superpixels SLIC was asked for; the superpixel size is
            H * W / n_segments.
        min_size_factor: pieces smaller than this share of a superpixel are merged (skimage's
            default 0.5).

    Returns:
        (H, W) int32 labels 0..k-1, each segment 4-connected.
    """
    pieces = _connected_pieces(labels, background=-1, connectivity=1).astype(np.int32) - 1
    n = int(pieces.max()) + 1
    min_size = max(1, int(min_size_factor * labels.size / max(1, n_segments)))
    for _ in range(_MAX_ROUNDS):
        pieces, n, merged = _merge_round(pieces, n, min_size)
        if not merged:
            break
    return pieces
