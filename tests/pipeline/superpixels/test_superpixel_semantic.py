"""Score upsampling, cosine scoring and instance splitting, checked against torch and by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.semantic import (
    components_per_class,
    cosine_scores,
    semantic_result,
    split_instances_by_class,
    upsampled_argmax,
)


@pytest.mark.parametrize("n_classes", [1, 5, 300])  # 300 > the 128-channel chunk
def test_upsampled_argmax_matches_torch_bilinear(n_classes: int) -> None:
    rng = np.random.default_rng(n_classes)
    scores = rng.normal(size=(n_classes, 6, 9)).astype(np.float32)
    ours = upsampled_argmax(scores, 23, 37)
    up = F.interpolate(torch.from_numpy(scores)[None], size=(23, 37), mode="bilinear", align_corners=False)
    theirs = up[0].argmax(dim=0).numpy()
    assert ours.dtype == np.int16 and ours.shape == (23, 37)
    # Float rounding may flip a near tie; anything more would be a different interpolation.
    assert (ours == theirs).mean() > 0.995


def test_cosine_scores_ignore_embedding_length() -> None:
    embeddings = np.zeros((2, 1, 3), dtype=np.float32)
    embeddings[:, 0, 0] = (3.0, 0.0)  # along x
    embeddings[:, 0, 1] = (0.0, 0.5)  # along y
    embeddings[:, 0, 2] = (1.0, 1.0)  # diagonal
    text = np.array([[2.0, 0.0], [0.0, 1.0]], dtype=np.float32)
    scores = cosine_scores(embeddings, text)
    np.testing.assert_allclose(scores[:, 0, :], [[1.0, 0.0, 2**-0.5], [0.0, 1.0, 2**-0.5]], atol=1e-6)
    with pytest.raises(SuperpixelError, match="share D"):
        cosine_scores(embeddings, np.ones((2, 3), np.float32))


def test_components_use_8_connectivity_per_class() -> None:
    classes = np.array(
        [
            [1, 0, 0, 2],
            [0, 1, 0, 0],  # the two 1s touch diagonally: one component
            [0, 0, 0, 1],  # this 1 is separate
            [2, 0, 0, 0],  # the two 2s are far apart: two components
        ],
        dtype=np.int16,
    )
    instances = components_per_class(classes)
    assert len(np.unique(instances)) == 5  # class 0 (one blob), class 1 (two), class 2 (two)
    assert instances[0, 0] == instances[1, 1] != instances[2, 3]
    assert instances[0, 3] != instances[3, 0]
    for cls in (0, 1, 2):  # every instance holds a single class
        assert not set(np.unique(instances[classes == cls])) & set(np.unique(instances[classes != cls]))


def test_model_instances_are_split_where_classes_differ() -> None:
    instance_ids = np.array([[5, 5, 9], [5, 5, 9]])
    classes = np.array([[0, 1, 1], [0, 1, 1]], dtype=np.int16)
    keys = split_instances_by_class(instance_ids, classes)
    assert len(np.unique(keys)) == 3  # (5, 0), (5, 1), (9, 1)
    assert keys[0, 1] == keys[1, 1] != keys[0, 2]


def test_semantic_result_from_scores_with_and_without_instances() -> None:
    # Two classes on a 2x2 score grid, upsampled to 4x4: left half class 0, right half class 1.
    scores = np.zeros((2, 2, 2), dtype=np.float32)
    scores[0, :, 0] = 1.0
    scores[1, :, 1] = 1.0
    result = semantic_result(scores, 4, 4)
    expected = np.array([[0, 0, 1, 1]] * 4, dtype=np.int16)
    np.testing.assert_array_equal(result.class_map, expected)
    assert result.n_segments == 2
    np.testing.assert_array_equal(result.instance_area, [8, 8])
    np.testing.assert_array_equal(result.segment_class[result.segments], result.class_map)
    # A low-resolution instance map that cuts each half into top and bottom gives four segments.
    with_instances = semantic_result(scores, 4, 4, instance_ids=np.array([[0], [1]]))
    assert with_instances.n_segments == 4
    np.testing.assert_array_equal(with_instances.instance_area, [4, 4, 4, 4])
    np.testing.assert_array_equal(with_instances.segment_class[with_instances.segments], expected)
