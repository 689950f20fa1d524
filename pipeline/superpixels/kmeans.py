"""Seeded k-means (k-means++ initialisation, then Lloyd iterations) in numpy, for `feature_clusters`.

Pure and deterministic: the same points, k and seed give the same centroids on every machine (one
`numpy.random.Generator`, float64 accumulation). Distances are computed in chunks, so memory stays at
O(chunk x k) whatever the number of points. scikit-learn is a test dependency only; this is ~60 lines.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import SuperpixelError

logger = logging.getLogger(__name__)

_CHUNK = 16384


@dataclass(frozen=True)
class KMeansFit:
    """A fitted k-means.

    Attributes:
        centroids: (k, D) float32 cluster centres.
        inertia: sum of squared distances of the points to their nearest centre.
        iterations: Lloyd iterations run.
    """

    centroids: np.ndarray
    inertia: float
    iterations: int


def nearest_centroid(points: np.ndarray, centroids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) int64 index of each point's nearest centre (ties: the lower index) and (N,) its squared distance."""
    c = centroids.astype(np.float64)
    c_sq = (c * c).sum(axis=1)
    labels = np.empty(points.shape[0], dtype=np.int64)
    dist = np.empty(points.shape[0], dtype=np.float64)
    for start in range(0, points.shape[0], _CHUNK):
        x = points[start:start + _CHUNK].astype(np.float64)
        d = (x * x).sum(axis=1, keepdims=True) - 2.0 * x @ c.T + c_sq
        labels[start:start + _CHUNK] = d.argmin(axis=1)
        dist[start:start + _CHUNK] = np.maximum(d[np.arange(d.shape[0]), labels[start:start + _CHUNK]], 0.0)
    return labels, dist


def _cluster_sums(x: np.ndarray, labels: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(k, D) sum of the points of each cluster (zero rows for empty ones); a sort and `reduceat`,
    ~10x faster than `np.add.at` on 100k x 768 features."""
    order = np.argsort(labels, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    sums = np.zeros((counts.shape[0], x.shape[1]), dtype=np.float64)
    present = counts > 0
    sums[present] = np.add.reduceat(x[order], starts[present], axis=0)
    return sums


def kmeans_plus_plus(points: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): each new centre drawn with probability ~ D(x)^2."""
    centres = [int(rng.integers(points.shape[0]))]
    _, dist = nearest_centroid(points, points[centres])
    for _ in range(1, k):
        total = dist.sum()
        # All points on the chosen centres (fewer distinct points than k): any point will do.
        index = int(rng.integers(points.shape[0])) if total <= 0 else int(rng.choice(points.shape[0], p=dist / total))
        centres.append(index)
        _, new = nearest_centroid(points, points[[index]])
        dist = np.minimum(dist, new)
    return points[centres].astype(np.float64)


def fit_kmeans(points: np.ndarray, k: int, *, seed: int, max_iter: int = 50, tol: float = 1e-4) -> KMeansFit:
    """Lloyd's k-means from a k-means++ start.

    Args:
        points: (N, D) float features, N >= k.
        k: number of clusters.
        seed: the generator's seed (same inputs and seed, same result).
        max_iter: at most this many Lloyd iterations.
        tol: stop when no centre moves by more than `tol` times the points' RMS spread.

    Returns:
        The fit; an emptied cluster is re-seeded on the point farthest from its centre.

    Raises:
        SuperpixelError: fewer points than clusters, k < 1, or non-finite features.
    """
    if points.ndim != 2 or k < 1 or points.shape[0] < k:
        raise SuperpixelError(f"k-means needs (N, D) points with N >= k >= 1, got {points.shape} for k={k}; "
                              "sample more images (superpixels.feature_clusters.sample_images) or lower k")
    if not np.isfinite(points).all():
        raise SuperpixelError("k-means got non-finite features; check the teacher's checkpoint and inputs")
    rng = np.random.default_rng(seed)
    x = points.astype(np.float64)
    centroids = kmeans_plus_plus(x, k, rng)
    spread = float(np.sqrt(((x - x.mean(axis=0)) ** 2).sum(axis=1).mean())) or 1.0
    iterations = 0
    for iterations in range(1, max_iter + 1):
        labels, dist = nearest_centroid(x, centroids)
        counts = np.bincount(labels, minlength=k)
        new = np.where(counts[:, None] > 0, _cluster_sums(x, labels, counts) / np.maximum(counts, 1)[:, None], centroids)
        for empty in np.flatnonzero(counts == 0):
            far = int(dist.argmax())
            new[empty] = x[far]
            dist[far] = 0.0
        shift = float(np.sqrt(((new - centroids) ** 2).sum(axis=1)).max())
        centroids = new
        if shift <= tol * spread:
            break
    _, dist = nearest_centroid(x, centroids)
    logger.debug("k-means: k=%d on %d points, %d iterations, inertia %.4g", k, x.shape[0], iterations, dist.sum())
    return KMeansFit(centroids=centroids.astype(np.float32), inertia=float(dist.sum()), iterations=iterations)
