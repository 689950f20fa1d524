"""The superpixels stage decodes nothing itself, runs the teacher once and sums its maps over each
camera's superpixels; features adds the sums into the unified ids: together they equal running the
teacher on the images and pooling over the unified id maps directly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.base.records import CameraImages, CameraTruth
from superflow.pipeline.base.errors import StageError
from superflow.pipeline.stages.features import pool_features
from superflow.pipeline.stages.superpixels import SuperpixelSettings, segment_sample, teacher_maps
from superflow.pipeline.stages.unify import (Superpoints, SuperpixelTable, image_id_map, segment_superpixels,
                                             superpixel_table)
from superflow.pipeline.superpixels.backends import make_segmenter
from superflow.pipeline.superpixels.settings import SuperpixelConfig
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.pooling import pooled_features_views, summed_features_views
from superflow.pipeline.teachers.settings import TeacherConfig


def _images(rng: np.random.Generator) -> CameraImages:
    return CameraImages(rgb=tuple(rng.integers(0, 256, (45, 80, 3), dtype=np.uint8) for _ in range(2)))


def _settings(align_corners: bool = False) -> SuperpixelSettings:
    return SuperpixelSettings(cameras=None, superpixels=None, teacher=None, align_corners=align_corners)


def _superpoints(superpixels, table):  # type: ignore[no-untyped-def]
    segment_ids = segment_superpixels(list(superpixels.results), table)
    return Superpoints(table, np.zeros(0, np.int32), np.zeros(len(table), np.int32), segment_ids)


@pytest.mark.parametrize("align_corners", [False, True])
def test_superpixels_then_features_equal_the_direct_computation(align_corners: bool) -> None:
    rng = np.random.default_rng(47)
    images = _images(rng)
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    segmenter = make_segmenter(SuperpixelConfig(backend="slic_fast"))
    superpixels, sums = segment_sample(images, segmenter, teacher, _settings(align_corners))
    with torch.no_grad():
        direct = teacher(torch.stack([teacher.preprocess(i) for i in images.rgb])).numpy()
    np.testing.assert_array_equal(teacher_maps(images, teacher), direct)
    assert not superpixels.semantic and superpixels.num_classes == 0
    assert all(r.segments.dtype == np.uint8 for r in superpixels.results)  # stored narrow: ~150 ids fit 8 bits
    # What is stored is one float64 row a raw superpixel, the cameras one after the other: no maps.
    raw = sum(r.n_segments for r in superpixels.results)
    assert sums.sums.shape == (raw, 64) and sums.sums.dtype == np.float64 and sums.teacher == teacher.name
    np.testing.assert_array_equal(sums.counts, np.concatenate([r.instance_area for r in superpixels.results]))
    table = superpixel_table(list(superpixels.results), semantic=False)
    superpoints = _superpoints(superpixels, table)
    features = pool_features(superpoints, sums)
    # Class-agnostic ids: each camera's segment ids offset by the segments of the cameras before it.
    ids = [(r.segments.astype(np.int64) + table.image_offsets[c]).astype(np.int32) for c, r in enumerate(superpixels.results)]
    assert all(np.array_equal(image_id_map(r, i), want)
               for r, i, want in zip(superpixels.results, superpoints.segment_superpixel, ids))
    expected = pooled_features_views(list(zip(torch.from_numpy(direct), ids)), len(table),
                                     align_corners=align_corners).features.numpy()
    np.testing.assert_array_equal(features.pooled, expected.astype(np.float16))
    assert features.pooled.shape == (len(table), 64) and features.feature_dim == 64


def test_features_of_merged_ids_equal_pooling_the_unified_maps() -> None:
    """Semantic ids: the raw superpixels of both cameras merge into a few shared classes (one class
    unused, one raw superpixel mapped to no id): the sums of sums equal pooling the unified id maps
    (in float64 to 1e-12), and the stored float16 rows are the same."""
    rng = np.random.default_rng(3)
    images = _images(rng)
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    superpixels, sums = segment_sample(images, make_segmenter(SuperpixelConfig(backend="slic_fast")), teacher, _settings())
    classes = 5  # class 4 is never used
    segment_ids = tuple(((np.arange(r.n_segments) * 3 + c) % 4).astype(np.int32) for c, r in enumerate(superpixels.results))
    segment_ids[1][0] = -1  # a superpixel outside the id space: its pixels are ignored
    table = SuperpixelTable(camera=np.full(classes, -1, np.int16), class_id=np.arange(classes, dtype=np.int16),
                            pixel_count=np.zeros(classes, np.int32), image_offsets=np.zeros(3, np.int64), semantic=True)
    superpoints = Superpoints(table, np.zeros(0, np.int32), np.zeros(classes, np.int32), segment_ids)
    features = pool_features(superpoints, sums)
    maps = teacher_maps(images, teacher)
    id_maps = [image_id_map(r, i) for r, i in zip(superpixels.results, segment_ids)]
    direct = summed_features_views(list(zip(torch.from_numpy(maps), id_maps)), classes)
    merged = np.zeros((classes, 64))
    keep = np.concatenate(segment_ids) >= 0
    np.add.at(merged, np.concatenate(segment_ids)[keep], sums.sums[keep])
    np.testing.assert_allclose(merged, direct.sums.numpy(), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(features.pooled, direct.mean().features.numpy().astype(np.float16))
    assert not features.pooled[4].any() and features.pooled[:4].any(axis=1).all()


def test_features_refuse_sums_of_other_superpixels() -> None:
    rng = np.random.default_rng(8)
    images = _images(rng)
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    superpixels, sums = segment_sample(images, make_segmenter(SuperpixelConfig(backend="slic_fast")), teacher, _settings())
    table = superpixel_table(list(superpixels.results), semantic=False)
    superpoints = _superpoints(superpixels, table)
    fewer = type(sums)(sums=sums.sums[:-1], counts=sums.counts[:-1], teacher=sums.teacher)
    with pytest.raises(StageError, match="re-run from the superpixels stage"):
        pool_features(superpoints, fewer)


def test_ground_truth_superpixels_come_from_the_annotation_maps() -> None:
    class_map = np.zeros((6, 8), np.int16)
    class_map[:, 4:] = 3  # stuff: two components (class 0 and class 3)
    instance = np.zeros((6, 8), np.int32)
    instance[1:3, 1:3] = 7  # one object of class 0 inside the class-0 region
    images = CameraImages(rgb=(np.zeros((6, 8, 3), np.uint8),), truth=(CameraTruth(class_map, instance),))
    segmenter = make_segmenter(SuperpixelConfig(backend="synthetic_gt"))
    (result,) = segmenter.segment(images)
    assert segmenter.semantic and segmenter.num_classes == 17
    assert result.n_segments == 3
    np.testing.assert_array_equal(result.class_map, class_map)
    assert len(np.unique(result.segments[instance == 7])) == 1
    assert result.segments[1, 1] != result.segments[0, 0]
    with pytest.raises(SuperpixelError, match="annotation maps"):
        segmenter.segment(CameraImages(rgb=images.rgb))


def test_feature_clusters_reuse_the_teacher_maps_of_the_stage() -> None:
    """The superpixels stage runs the teacher once: feature_clusters labels from those maps exactly as
    from its own forward pass."""
    rng = np.random.default_rng(5)
    images = _images(rng)
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    maps = teacher_maps(images, teacher)
    patches = maps[0].reshape(64, -1).T  # centres on real patch features, so the labels vary
    centroids = (patches[[0, 5, 11, 23]] / np.linalg.norm(patches[[0, 5, 11, 23]], axis=1, keepdims=True)).astype(np.float32)
    segmenter = make_segmenter(SuperpixelConfig(backend="feature_clusters"), teacher=teacher, centroids=centroids)
    own = segmenter.segment(images)
    superpixels, _ = segment_sample(images, segmenter, teacher, _settings())
    for a, b in zip(own, superpixels.results):
        np.testing.assert_array_equal(a.class_map, b.class_map)
        np.testing.assert_array_equal(a.segments, b.segments)
    assert superpixels.semantic and superpixels.num_classes == 4
    assert len(np.unique(own[0].class_map)) > 1
    swapped = segmenter.segment(images, maps[::-1].copy())  # the maps given are the ones used
    assert not np.array_equal(swapped[0].class_map, own[0].class_map)
