"""Stage `unify`: one superpixel id space per sample, and a superpoint id per point.

Paper Section 4.1 (view consistency alignment). Two id spaces, by backend:

- class-agnostic (SLIC): ids stay per image, offset per camera: camera c's segment s gets the sample
  id `offsets[c] + s`, where `offsets` is the running sum of the cameras' segment counts.
- semantic (ONNX class or text-prompt backends, `synthetic_gt`, `feature_clusters`): the sample id of
  a pixel is its class, so every view shares one id space of `num_classes` ids (e.g. 17 = 16 classes +
  background). Before the table is built, `unify_sample` aligns the views on the images
  (`view_consistency.py`, `docs/VIEW_CONSISTENCY.md`): an instance that a shared point finds in a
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
from superflow.pipeline.base.records import LidarScan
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


def image_id_map(result: SuperpixelResult, table: SuperpixelTable, camera: int) -> np.ndarray:
    """The (H, W) int32 map of one image's pixels in the sample's unified id space."""
    if table.semantic:
        if result.class_map is None:
            raise StageError(f"camera {camera}: semantic ids need a class map")
        return result.class_map.astype(np.int32)
    return (result.segments.astype(np.int64) + table.image_offsets[camera]).astype(np.int32)


def assign_superpoints(
    num_points: int, pairs: PixelPairs, results: Sequence[SuperpixelResult], table: SuperpixelTable
) -> np.ndarray:
    """The superpoint id of every point: the id of the largest-area instance it lands in, or -1.

    Args:
        num_points: N, the size of the projected cloud.
        pairs: its point-to-pixel pairs (a point may appear once per camera that sees it).
        results: the per-camera superpixels, in the sample's camera order.
        table: the sample's unified table.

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
        if table.semantic:
            sample_id = result.segment_class[seg] if result.segment_class is not None else np.full(sel.size, -1)
        else:
            sample_id = seg + table.image_offsets[c]
        points = pairs.point_index[sel]
        wins = area > best[points]
        best[points[wins]] = area[wins]
        out[points[wins]] = sample_id[wins].astype(np.int32)
    return out


def point_counts(superpoints: np.ndarray, num_superpixels: int) -> np.ndarray:
    """(M,) int32 number of points per superpoint id (points with -1 are not counted)."""
    valid = superpoints[superpoints >= 0].astype(np.int64)
    return np.bincount(valid, minlength=num_superpixels).astype(np.int32)


@dataclass(frozen=True)
class Superpoints:
    """A sample's unified superpixel table and the superpoint of each keyframe point.

    Attributes:
        table: the unified id space (row m describes superpixel m).
        superpoint: (N,) int32 id per keyframe point, -1 where no camera sees it.
        point_count: (M,) int32 points per id.
        instance_class: per camera the view-consistent class of each instance (semantic superpixels
            with view consistency), else None; `aligned_results` applies it.
    """

    table: SuperpixelTable
    superpoint: np.ndarray
    point_count: np.ndarray
    instance_class: tuple[np.ndarray, ...] | None


@dataclass(frozen=True)
class UnifySettings:
    """view_consistency: `unify.view_consistency`."""

    view_consistency: bool


def aligned_results(superpixels: SampleSuperpixels, superpoints: Superpoints) -> list[SuperpixelResult]:
    """A sample's superpixels as `unify` left them: with its view-consistent classes where it set any."""
    results = list(superpixels.results)
    if superpoints.instance_class is None:
        return results
    return with_instance_classes(results, list(superpoints.instance_class))


def unify_sample(superpixels: SampleSuperpixels, points: LidarScan, pairs: PixelPairs,
                 settings: UnifySettings) -> Superpoints:
    """Stage `unify`: the sample's unified superpixel table and a superpoint id per keyframe point.

    With semantic superpixels and view consistency, the minority instances of overlapping views first
    take their dominant instance's class (`view_consistency.py`); sweeps and features apply the same.
    """
    results = list(superpixels.results)
    semantic = superpixels.semantic
    instance_class = None
    if semantic and settings.view_consistency:
        instance_class = tuple(dominant_instance_classes(len(points), pairs, results))
        results = with_instance_classes(results, list(instance_class))
    table = superpixel_table(results, semantic=semantic, num_classes=superpixels.num_classes,
                             view_consistency=settings.view_consistency)
    superpoint = assign_superpoints(len(points), pairs, results, table)
    return Superpoints(table, superpoint, point_counts(superpoint, len(table)), instance_class)
