"""The superpixels stage decodes nothing itself and runs the teacher once; features pools its maps:
together they equal running the teacher on the images and pooling over the unified ids directly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.base.records import CameraImages, CameraTruth
from superflow.pipeline.stages.features import FeatureSettings, pool_features
from superflow.pipeline.stages.superpixels import segment_sample
from superflow.pipeline.stages.unify import Superpoints, image_id_map, segment_superpixels, superpixel_table
from superflow.pipeline.superpixels.backends import make_segmenter
from superflow.pipeline.superpixels.settings import SuperpixelConfig
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.pooling import pooled_features_views
from superflow.pipeline.teachers.settings import TeacherConfig


def _images(rng: np.random.Generator) -> CameraImages:
    return CameraImages(rgb=tuple(rng.integers(0, 256, (45, 80, 3), dtype=np.uint8) for _ in range(2)))


def test_superpixels_then_features_equal_the_direct_computation() -> None:
    rng = np.random.default_rng(47)
    images = _images(rng)
    teacher = build_teacher(TeacherConfig(name="demo", input_size=(32, 48)))
    segmenter = make_segmenter(SuperpixelConfig(backend="slic_fast"))
    superpixels, maps = segment_sample(images, segmenter, teacher)
    assert maps.maps.shape == (2, 64, 4, 6) and maps.maps.dtype == np.float32 and maps.teacher == teacher.name
    with torch.no_grad():
        direct = teacher(torch.stack([teacher.preprocess(i) for i in images.rgb])).numpy()
    np.testing.assert_array_equal(maps.maps, direct)
    assert not superpixels.semantic and superpixels.num_classes == 0
    assert all(r.segments.dtype == np.uint8 for r in superpixels.results)  # stored narrow: ~150 ids fit 8 bits
    table = superpixel_table(list(superpixels.results), semantic=False)
    segment_ids = segment_superpixels(list(superpixels.results), table)
    superpoints = Superpoints(table, np.zeros(0, np.int32), np.zeros(len(table), np.int32), segment_ids)
    features = pool_features(superpixels, superpoints, maps, FeatureSettings(align_corners=False))
    # Class-agnostic ids: each camera's segment ids offset by the segments of the cameras before it.
    ids = [(r.segments.astype(np.int64) + table.image_offsets[c]).astype(np.int32) for c, r in enumerate(superpixels.results)]
    assert all(np.array_equal(image_id_map(r, i), want) for r, i, want in zip(superpixels.results, segment_ids, ids))
    expected = pooled_features_views(list(zip(torch.from_numpy(direct), ids)), len(table)).features.numpy()
    np.testing.assert_array_equal(features.pooled, expected.astype(np.float16))
    assert features.pooled.shape == (len(table), 64) and features.feature_dim == 64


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
    _, first = segment_sample(images, make_segmenter(SuperpixelConfig(backend="slic_fast")), teacher)
    patches = first.maps[0].reshape(64, -1).T  # centres on real patch features, so the labels vary
    centroids = (patches[[0, 5, 11, 23]] / np.linalg.norm(patches[[0, 5, 11, 23]], axis=1, keepdims=True)).astype(np.float32)
    segmenter = make_segmenter(SuperpixelConfig(backend="feature_clusters"), teacher=teacher, centroids=centroids)
    own = segmenter.segment(images)
    superpixels, maps = segment_sample(images, segmenter, teacher)
    for a, b in zip(own, superpixels.results):
        np.testing.assert_array_equal(a.class_map, b.class_map)
        np.testing.assert_array_equal(a.segments, b.segments)
    assert superpixels.semantic and superpixels.num_classes == 4
    assert len(np.unique(own[0].class_map)) > 1
    swapped = segmenter.segment(images, maps.maps[::-1].copy())  # the maps given are the ones used
    assert not np.array_equal(swapped[0].class_map, own[0].class_map)
