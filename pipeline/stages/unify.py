"""Stage `unify`: one superpixel id space per sample, and a superpoint id per point.

Paper Section 4.1 (view consistency alignment). Two id spaces, by backend:

- class-agnostic (SLIC): ids stay per image, offset per camera: camera c's segment s gets the sample
  id `offsets[c] + s`, where `offsets` is the running sum of the cameras' segment counts.
- semantic (ONNX class or text-prompt backends, `synthetic_gt`, `feature_clusters`): the sample id of
  a pixel is its class, so every view shares one id space of `num_classes` ids (e.g. 17 = 16 classes +
  background). Before the table is built, `unify_sample` aligns the views on the images
  (`superpixels/view_consistency.py`, `docs/VIEW_CONSISTENCY.md`): an instance that a shared point finds in a
  larger instance of another camera takes that dominant instance's class on all its pixels, so its
  points and pooled features follow. A point seen by two or more cameras then takes the class of the
  largest-area instance among the instances it lands in.

With `unify.view_consistency=false` a semantic backend's superpixels are kept per camera instance, as
SLIC's are (ids offset per camera, each superpixel keeping its class): the paper's "class-agnostic
VFM superpixels" baseline of the view-consistency ablation. Without one id space shared by time steps,
the temporal objectives then refuse to run.

The rule for a point seen by several cameras is the same for all: it takes the superpixel of the
largest-area instance (segment) it lands in; ties go to the first camera in the sample's order. A point
that no camera sees gets -1. Ids are int32 in storage and int64 in the trainer: no wraparound at any
batch size.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.projection import PixelPairs, pixel_of
from superflow.pipeline.stages.superpixels import SampleSuperpixels
from superflow.pipeline.superpixels.result import SuperpixelResult
from superflow.pipeline.superpixels.view_consistency import dominant_instance_classes, with_instance_classes


@dataclass(frozen=True)
class SuperpixelTable:
    """The sample's superpixels in its unified id space (row m describes id m).

    Attributes:
        camera: (M,) int16 camera index, or -1 where the id is shared by all views (semantic).
        class_id: (M,) int16 class, or -1 for class-agnostic backends.
        pixel_count: (M,) int32 pixels of the id over all images.
        image_offsets: (V+1,) int64, for class-agnostic backends the id offset of each camera (the ids
            of camera c are offsets[c] .. offsets[c+1]-1); all zeros for semantic backends.
        semantic: whether ids are classes shared by all views.
    """

    camera: np.ndarray
    class_id: np.ndarray
    pixel_count: np.ndarray
    image_offsets: np.ndarray
    semantic: bool

    def __len__(self) -> int:
        return int(self.camera.shape[0])


def superpixel_table(
    results: Sequence[SuperpixelResult], *, semantic: bool, num_classes: int = 0, view_consistency: bool = True
) -> SuperpixelTable:
    """Build the sample's unified superpixel table from its per-camera results.

    Args:
        results: one result per camera, in the sample's camera order.
        semantic: True for class-carrying backends; then `num_classes` ids are used.
        num_classes: size of the semantic id space (ignored for class-agnostic backends).
        view_consistency: for semantic backends, False keeps per-camera instances (see the module doc).

    Raises:
        StageError: a semantic table is asked of results without classes, or a class exceeds the space.
    """
    if not semantic or not view_consistency:
        counts = [int(r.instance_area.shape[0]) for r in results]
        offsets = np.zeros(len(results) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(counts)
        camera = np.repeat(np.arange(len(results), dtype=np.int16), counts)
        areas = np.concatenate([r.instance_area for r in results]) if results else np.zeros(0, np.int64)
        classes = np.full(camera.shape, -1, np.int16)
        if semantic and results:
            classes = np.concatenate([r.segment_class for r in results]).astype(np.int16)
        return SuperpixelTable(camera, classes, areas.astype(np.int32), offsets, False)
    pixel_count = np.zeros(num_classes, dtype=np.int64)
    for c, r in enumerate(results):
        if r.class_map is None:
            raise StageError(f"camera {c}: a semantic superpixel table needs class maps; the backend gave none")
        hist = np.bincount(r.class_map.ravel().astype(np.int64), minlength=num_classes)
        if hist.shape[0] > num_classes:
            raise StageError(f"camera {c}: class {hist.shape[0] - 1} is outside the {num_classes}-class id space")
        pixel_count += hist
    return SuperpixelTable(
        camera=np.full(num_classes, -1, np.int16),
        class_id=np.arange(num_classes, dtype=np.int16),
        pixel_count=pixel_count.astype(np.int32),
        image_offsets=np.zeros(len(results) + 1, dtype=np.int64),
        semantic=True,
    )


def segment_superpixels(results: Sequence[SuperpixelResult], table: SuperpixelTable) -> tuple[np.ndarray, ...]:
    """Per camera, the (n_c,) int32 id in the sample's unified space of each of its segments: its class
    (semantic table) or its segment id offset by the camera's (class-agnostic table)."""
    if table.semantic:
        for c, r in enumerate(results):
            if r.segment_class is None:
                raise StageError(f"camera {c}: semantic ids need the segments' classes; the backend gave none")
        return tuple(np.asarray(r.segment_class).astype(np.int32) for r in results)
    return tuple((np.arange(r.instance_area.shape[0], dtype=np.int64) + table.image_offsets[c]).astype(np.int32)
                 for c, r in enumerate(results))


def image_id_map(result: SuperpixelResult, segment_ids: np.ndarray) -> np.ndarray:
    """The (H, W) int32 map of one image's pixels in the sample's unified id space (`segment_ids`: that
    camera's entry of `segment_superpixels`)."""
    return segment_ids[result.segments]


def assign_superpoints(
    num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult], table: SuperpixelTable
) -> np.ndarray:
    """`superpoint_ids` with the segments' ids of `table`'s id space (`segment_superpixels`)."""
    return superpoint_ids(num_points, pairs, results, segment_superpixels(results, table))


def superpoint_ids(
    num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult], segment_ids: Sequence[np.ndarray]
) -> np.ndarray:
    """The superpoint id of every point: the id of the largest-area instance it lands in, or -1.

    Args:
        num_points: N, the size of the projected cloud.
        pairs: its point-to-pixel pairs (a point may appear once per camera that sees it).
        results: the per-camera superpixels, in the sample's camera order.
        segment_ids: per camera, the unified id of each segment (`segment_superpixels`).

    Returns:
        (N,) int32 superpoint ids in 0..M-1, -1 where no camera sees the point.
    """
    out = np.full(num_points, -1, dtype=np.int32)
    if len(pairs) == 0:
        return out
    rows, cols = pixel_of(pairs.uv)
    # The winner per point: largest instance area, then the first camera. A point appears at most once
    # per camera, so one pass per camera in order, replacing only on a strictly larger area, keeps the
    # first camera among equals in O(P) (a lexsort on (point, -area) costs ~3x more on a dense cloud).
    best = np.zeros(num_points, dtype=np.int64)  # instance areas are >= 1
    for c, result in enumerate(results):
        sel = np.flatnonzero(pairs.camera == c)
        if sel.size == 0:
            continue
        seg = result.segments[rows[sel], cols[sel]].astype(np.int64)
        area = result.instance_area[seg]
        sample_id = segment_ids[c][seg]
        points = pairs.point_index[sel]
        wins = area > best[points]
        best[points[wins]] = area[wins]
        out[points[wins]] = sample_id[wins]
    return out


def point_counts(superpoints: np.ndarray, num_superpixels: int) -> np.ndarray:
    """(M,) int32 number of points per superpoint id (points with -1 are not counted)."""
    valid = superpoints[superpoints >= 0].astype(np.int64)
    return np.bincount(valid, minlength=num_superpixels).astype(np.int32)


@dataclass(frozen=True)
class Superpoints:
    """A sample's unified superpixel table, the superpoint of each keyframe point, and each camera
    segment's unified id (what sweeps and features read: no stage re-derives the view-consistent classes).

    Attributes:
        table: the unified id space (row m describes superpixel m).
        superpoint: (N,) int32 id per keyframe point, -1 where no camera sees it.
        point_count: (M,) int32 points per id.
        segment_superpixel: per camera, (n_c,) int32 unified id of each of its segments (with semantic
            superpixels and view consistency: the segment's view-consistent class).
    """

    table: SuperpixelTable
    superpoint: np.ndarray
    point_count: np.ndarray
    segment_superpixel: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class UnifySettings:
    """view_consistency: `unify.view_consistency`."""

    view_consistency: bool


def unify_sample(superpixels: SampleSuperpixels, pairs: PixelPairs, settings: UnifySettings) -> Superpoints:
    """Stage `unify`: the sample's unified superpixel table and a superpoint id per keyframe point.

    With semantic superpixels and view consistency, the minority instances of overlapping views first
    take their dominant instance's class (`superpixels/view_consistency.py`); the segments' resulting ids
    are stored for sweeps and features.
    """
    results = list(superpixels.results)
    if superpixels.semantic and settings.view_consistency:
        results = with_instance_classes(results, dominant_instance_classes(pairs.num_points, pairs, results))
    table = superpixel_table(results, semantic=superpixels.semantic, num_classes=superpixels.num_classes,
                             view_consistency=settings.view_consistency)
    segment_ids = segment_superpixels(results, table)
    superpoint = superpoint_ids(pairs.num_points, pairs, results, segment_ids)
    return Superpoints(table, superpoint, point_counts(superpoint, len(table)), segment_ids)
