"""View consistency alignment on the images (paper Sec. 4.1, second stage): the rule of `docs/VIEW_CONSISTENCY.md`.

Neighbouring cameras overlap, so a LiDAR point near an image edge can land in an instance of camera a
and in an instance of camera b whose classes disagree. The paper unifies them "according to the
dominant (largest-area) instance". Here the *minority instance itself* is rewritten: it takes the
dominant instance's class in its own image, on all its pixels, so everything computed from the class
maps afterwards follows (the unified superpixel table and its pixel counts, the superpoints of all the
instance's points, keyframe and sweeps alike, and the teacher features pooled per class).

The rule, on a sample's per-camera semantic results and its point-to-pixel pairs:

1. Every instance (camera c, segment s) gets a strength rank: larger area first, then the earlier
   camera, then the lower segment id. It is a total order.
2. For every point seen by two or more cameras, the instance it lands in with the best rank is the
   point's dominant instance; every other instance it lands in is dominated by it.
3. Each instance with at least one dominated point holds a vote over its shared points (those seen
   by two or more cameras): each such point votes for the final class of its dominant instance (the
   instance itself, with its own class, where it dominates). The most voted other class is the
   candidate; among other classes with equal votes, the one backed by the strongest dominator.
4. The instance takes the candidate class only when the evidence is real: it has strictly more votes
   than the instance's own class, at least MIN_VOTES (2) votes, and at least MIN_SHARE (25%) of all
   the instance's points (shared or not) as votes. Otherwise it keeps its class. So one boundary
   point never flips an instance (a 60-px car with 40 points, one of them also seen on a larger road,
   stays a car: it would need 10 road votes), nor does a car whose overlap mostly lands on the
   (larger) car of the next view; an instance whose overlap is outvoted over a real share of its
   points takes the dominant class on all its pixels.
5. Dominators rank before what they dominate, so resolving instances in rank order makes chains (a
   small instance dominated by a medium one, itself dominated by a large one) end in the largest
   one's class, independently of camera order.

Segments, areas and instance ids are unchanged; only `class_map` and `segment_class` are rewritten.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.projection import PixelPairs, pixel_of
from superflow.pipeline.superpixels.result import SuperpixelResult

# The support a rewrite needs (rule step 4, docs/VIEW_CONSISTENCY.md): votes for the new class from at
# least MIN_VOTES shared points and at least MIN_SHARE of all the instance's points.
MIN_VOTES = 2
MIN_SHARE = 0.25


def _instance_ranks(results: Sequence[SuperpixelResult]) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (V+1,), rank (G,)) of the sample's G instances, numbered camera-major (offsets[c] + s)."""
    areas = [np.asarray(r.instance_area, dtype=np.int64) for r in results]
    offsets = np.zeros(len(results) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([a.shape[0] for a in areas])
    area = np.concatenate(areas) if areas else np.zeros(0, np.int64)
    # Global ids are camera-major, so a stable sort on -area breaks ties by camera, then segment id.
    order = np.argsort(-area, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    return offsets, rank


def _pair_instances(pairs: PixelPairs, results: Sequence[SuperpixelResult], offsets: np.ndarray) -> np.ndarray:
    """(P,) int64 global instance id (offsets[c] + segment) of the pixel of every pair."""
    rows, cols = pixel_of(pairs.uv)
    hit = np.empty(len(pairs), dtype=np.int64)
    for c, result in enumerate(results):
        sel = np.flatnonzero(pairs.camera == c)
        hit[sel] = np.asarray(result.segments)[rows[sel], cols[sel]].astype(np.int64) + offsets[c]
    return hit


def _votes_needed(hit: np.ndarray, num_instances: int, min_votes: int, min_share: float) -> np.ndarray:
    """(G,) int64 votes a rewrite of each instance needs: max(min_votes, ceil(min_share x its points)).

    An instance's points are the pairs landing in it, shared or not (a point lands at most once per
    camera). The small tolerance keeps e.g. 0.1 x 30 at 3 votes despite its rounding to 3.0000000000000004.
    """
    share = np.ceil(min_share * np.bincount(hit, minlength=num_instances) - 1e-9).astype(np.int64)
    return np.maximum(min_votes, share)


def dominant_instance_classes(
    num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult], *,
    min_votes: int = MIN_VOTES, min_share: float = MIN_SHARE,
) -> list[np.ndarray]:
    """The class of every instance after view consistency alignment (rule in the module docstring).

    Args:
        num_points: N, the size of the projected cloud (pairs index 0..N-1).
        pairs: its point-to-pixel pairs (a point appears at most once per camera).
        results: the per-camera semantic results, in the sample's camera order.
        min_votes, min_share: the support a rewrite needs (step 4): at least `min_votes` votes for the
            new class, and at least `min_share` of the instance's points (1 and 0.0: no support test).

    Returns:
        One (n_c,) int16 array per camera: the new `segment_class` of each of its instances.

    Raises:
        StageError: a result carries no classes, or the support settings are out of range.
    """
    if min_votes < 1 or not 0.0 <= min_share <= 1.0:
        raise StageError(f"view consistency support: min_votes must be >= 1 and min_share in [0, 1], "
                         f"got {min_votes} and {min_share}")
    for c, r in enumerate(results):
        if r.segment_class is None:
            raise StageError(f"camera {c}: view consistency needs semantic superpixels (classes); the backend gave none")
    offsets, rank = _instance_ranks(results)
    classes = np.concatenate([np.asarray(r.segment_class, np.int16) for r in results])
    if len(pairs) == 0:
        return [classes[offsets[c]:offsets[c + 1]].copy() for c in range(len(results))]
    hit = _pair_instances(pairs, results, offsets)
    need = _votes_needed(hit, rank.shape[0], min_votes, min_share)
    points = pairs.point_index.astype(np.int64)
    best_rank = np.full(num_points, rank.shape[0], dtype=np.int64)
    np.minimum.at(best_rank, points, rank[hit])
    # Rank -> instance id, so the dominant instance of each point is the one holding its best rank.
    by_rank = np.argsort(rank)
    dominant = by_rank[best_rank[points]]
    # Only points seen by two or more cameras vote. Group their pairs by instance, instances in rank
    # order and, within one, dominants strongest first (an instance's own pairs come last).
    shared = np.bincount(points, minlength=num_points)[points] > 1
    order = np.lexsort((rank[dominant[shared]], rank[hit[shared]]))
    inst, dom = hit[shared][order], dominant[shared][order]
    starts = np.flatnonzero(np.r_[True, inst[1:] != inst[:-1]]) if inst.size else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], inst.shape[0]].astype(np.int64)
    final = classes.copy()
    for start, end in zip(starts, ends):
        instance = inst[start]
        if dom[start] == instance:
            continue  # no point of it is dominated
        # Dominators rank before the instance, so their final classes are already settled.
        final[instance] = _vote(final[dom[start:end]], int(classes[instance]), int(need[instance]))
    return [final[offsets[c]:offsets[c + 1]] for c in range(len(results))]


def _vote(votes: np.ndarray, own: int, need: int) -> int:
    """The class an instance takes from its shared points' votes (in dominator strength order): the
    most voted other class if it has strictly more votes than `own` and at least `need`; among tied
    others, the one backed by the strongest instance (its first vote)."""
    values, first, counts = np.unique(votes, return_index=True, return_counts=True)
    own_votes = int(counts[values == own].sum())
    others = values != own
    if not others.any():
        return own
    best = max(np.flatnonzero(others), key=lambda i: (counts[i], -first[i]))
    return int(values[best]) if counts[best] > own_votes and counts[best] >= need else own


def with_instance_classes(
    results: Sequence[SuperpixelResult], classes: Sequence[np.ndarray]
) -> list[SuperpixelResult]:
    """The results with each instance's class replaced by `classes` (and the class maps redrawn).

    A camera whose classes are unchanged keeps its result object (no full-image pass).
    """
    if len(classes) != len(results):
        raise StageError(f"{len(classes)} class arrays for {len(results)} cameras")
    out: list[SuperpixelResult] = []
    for c, (result, new) in enumerate(zip(results, classes)):
        new = np.asarray(new, dtype=np.int16)
        if result.segment_class is None or new.shape != result.segment_class.shape:
            raise StageError(f"camera {c}: {new.shape} instance classes for a result with "
                             f"{result.n_segments} instances (semantic results only)")
        if np.array_equal(new, result.segment_class):
            out.append(result)
            continue
        class_map = new[np.asarray(result.segments)]
        out.append(SuperpixelResult.trusted(result.segments, result.instance_area, class_map, new))
    return out


def view_consistent_results(
    num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult]
) -> list[SuperpixelResult]:
    """The sample's semantic results with every minority instance rewritten to its dominant class."""
    return with_instance_classes(results, dominant_instance_classes(num_points, pairs, results))
