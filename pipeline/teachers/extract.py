"""The features stage's pure core: one sample's camera images and segment maps in, pooled features out."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
import torch

from superflow.pipeline.errors import FeatureError
from superflow.pipeline.teachers.base import Teacher
from superflow.pipeline.teachers.pooling import DEFAULT_CHUNK_ROWS, PooledFeatures, SegmentMap, pooled_features_views

logger = logging.getLogger(__name__)


def sample_pooled_features(
    teacher: Teacher,
    images_rgb: Sequence[np.ndarray],
    segments: Sequence[SegmentMap],
    num_segments: int,
    *,
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
    align_corners: bool = False,
) -> PooledFeatures:
    """Run the teacher on all of a sample's images in one batch and pool over the shared id space.

    Args:
        teacher: any Teacher (its `name` must be stored with the result; "demo-random-init" marks a demo).
        images_rgb: V images, each (H_v, W_v, 3) uint8 RGB at full resolution.
        segments: V segment maps, each (H_v, W_v) with ids in [0, num_segments) or -1; ids index one
            space across the views (semantic classes, or per-camera SLIC ids already offset).
        num_segments: M.
        align_corners: the upsampling convention of the head (see pooling.bilinear_axis_weights).

    Returns:
        PooledFeatures: (M, E) float32 A_S F and (M,) int64 pixel counts (over all views).
    """
    if len(images_rgb) != len(segments) or not images_rgb:
        raise FeatureError(f"need one segment map per image, got {len(images_rgb)} images, {len(segments)} maps")
    for index, (image, seg) in enumerate(zip(images_rgb, segments)):
        if tuple(np.shape(seg)) != tuple(np.shape(image)[:2]):
            raise FeatureError(
                f"view {index}: segment map {tuple(np.shape(seg))} does not match image {tuple(np.shape(image)[:2])}"
            )
    batch = torch.stack([teacher.preprocess(image) for image in images_rgb])
    feature_maps = teacher(batch)
    views = list(zip(feature_maps, segments))
    return pooled_features_views(views, num_segments, chunk_rows=chunk_rows, align_corners=align_corners)
