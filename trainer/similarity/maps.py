"""Cosine-similarity maps of the paper's qualitative figure: 3D backbone features vs the 2D teacher's.

For one sample and one query point q:

* **3D**: ``cos(f_p, f_q)`` for every keyframe point p, f the backbone's per-point features (voxel
  features gathered back through the voxelisation's inverse index);
* **2D**: ``cos(g_s(p), g_s(q))`` with g the teacher's features **pooled per superpixel** as the shards
  store them (``features/pooled``) and s(p) the point's superpixel (``points/superpoint``). The shards
  hold neither images nor dense pixel features (training never decodes an image), so the teacher side
  is at superpixel granularity: each projected point is painted with its superpixel's similarity to the
  query's superpixel; points without a superpixel get NaN (not drawn).

Both are drawn at the points' pixels (``pairs/uv``) in the camera that sees q (its first pair). Pure
functions: the arrays a PNG is drawn from are computed here (`similarity_maps`) and can be checked
against a direct cosine computation; `render` draws them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from superflow.trainer.errors import TrainerError

_EPS = 1e-12


@dataclass(frozen=True)
class SimilarityMaps:
    """What the figure shows, for the points the query's camera sees.

    Attributes:
        query: the query point (sample-local row of ``points``).
        camera: camera index 0..C-1 of the panels.
        image_size: (width, height) of that camera's image, pixels.
        point_index: (K,) int64 rows of the points projected into ``camera``.
        uv: (K, 2) float32 their pixels (u along the width, v along the height).
        sim3d: (K,) float64 cosine similarity of their backbone features to the query's.
        sim2d: (K,) float64 cosine similarity of their superpixels' pooled teacher features to the query's
            superpixel's; NaN for points without a superpixel.
        query_uv: (2,) float32 the query's pixel in ``camera``.
    """

    query: int
    camera: int
    image_size: tuple[int, int]
    point_index: NDArray[np.int64]
    uv: NDArray[np.float32]
    sim3d: NDArray[np.float64]
    sim2d: NDArray[np.float64]
    query_uv: NDArray[np.float32]


def cosine_to(features: NDArray[np.floating], query: NDArray[np.floating]) -> NDArray[np.float64]:
    """(N,) cosine similarity of each row of (N, D) ``features`` to the (D,) ``query`` (0 for a zero row)."""
    f = np.asarray(features, dtype=np.float64)
    q = np.asarray(query, dtype=np.float64)
    norms = np.linalg.norm(f, axis=1) * np.linalg.norm(q)
    return (f @ q) / np.maximum(norms, _EPS)


def default_query(superpoint: NDArray[np.integer], pair_point: NDArray[np.integer], pair_camera: NDArray[np.integer],
                  pair_uv: NDArray[np.floating], image_size: NDArray[np.integer]) -> int:
    """The projected point with a superpixel nearest the centre of the lowest-numbered camera that has one."""
    usable = superpoint[pair_point] >= 0
    if not bool(usable.any()):
        raise TrainerError("no point of this sample is both projected into a camera and inside a superpixel; "
                           "pick another --sample")
    camera = int(pair_camera[usable].min())
    rows = np.flatnonzero(usable & (pair_camera == camera))
    centre = image_size[camera].astype(np.float64) / 2.0
    nearest = rows[np.argmin(np.linalg.norm(pair_uv[rows] - centre, axis=1))]
    return int(pair_point[nearest])


def similarity_maps(
    point_features: NDArray[np.floating],
    superpoint: NDArray[np.integer],
    pooled: NDArray[np.floating],
    pair_point: NDArray[np.integer],
    pair_camera: NDArray[np.integer],
    pair_uv: NDArray[np.floating],
    image_size: NDArray[np.integer],
    query: int,
) -> SimilarityMaps:
    """The 3D and 2D similarity of every projected point of the query's camera (module docstring).

    Args:
        point_features: (N, D) backbone features of the sample's keyframe points.
        superpoint: (N,) sample-local superpixel of each point, -1 = none.
        pooled: (M, E) pooled teacher features, row k = superpixel k.
        pair_point, pair_camera, pair_uv: the sample's point-to-pixel pairs, (P,), (P,), (P, 2).
        image_size: (C, 2) (width, height) per camera.
        query: the query point's row.
    """
    n = point_features.shape[0]
    if not 0 <= query < n:
        raise TrainerError(f"--point {query} is outside the sample's 0..{n - 1} points")
    seen = np.flatnonzero(pair_point == query)
    if seen.size == 0:
        projected = np.unique(pair_point)
        raise TrainerError(f"point {query} projects into no camera; projected points include {projected[:5].tolist()} "
                           "(or leave --point out to take one near the front camera's centre)")
    if superpoint[query] < 0:
        raise TrainerError(f"point {query} lies in no superpixel, so the teacher side has no query feature; pick a "
                           "point with points/superpoint >= 0 (or leave --point out)")
    first = int(seen[0])
    camera = int(pair_camera[first])
    rows = np.flatnonzero(pair_camera == camera)
    points = pair_point[rows].astype(np.int64)
    sim3d = cosine_to(point_features[points], point_features[query])
    teacher = cosine_to(pooled, pooled[int(superpoint[query])])
    spp = superpoint[points]
    sim2d = np.where(spp >= 0, teacher[np.maximum(spp, 0)], np.nan)
    width, height = (int(v) for v in image_size[camera])
    return SimilarityMaps(query=int(query), camera=camera, image_size=(width, height), point_index=points,
                          uv=np.asarray(pair_uv[rows], dtype=np.float32), sim3d=sim3d, sim2d=sim2d,
                          query_uv=np.asarray(pair_uv[first], dtype=np.float32))
