"""Stage `features`: the frozen 2D teacher run once per image, pooled over each superpixel.

The paper's 2D head (a 1x1 convolution, then bilinear upsampling) is linear, so the mean of the head's
output over a superpixel equals the head applied to the superpixel's mean of the *upsampled teacher
features*. That mean is what we store (`docs/FEATURES.md` gives the math and the departures): the
trainer's 2D side then is one (M, E) x (E, C) matmul, and no image or 2D network is touched in the loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from superflow.pipeline.stages.unify import SuperpixelTable, image_id_map
from superflow.pipeline.superpixels.result import SuperpixelResult
from superflow.pipeline.teachers.base import Teacher
from superflow.pipeline.teachers.extract import sample_pooled_features


def pool_sample_features(
    teacher: Teacher,
    images_rgb: Sequence[np.ndarray],
    results: Sequence[SuperpixelResult],
    table: SuperpixelTable,
    *,
    align_corners: bool = False,
) -> np.ndarray:
    """Teacher features of one sample, averaged over each of its unified superpixels.

    Args:
        teacher: the frozen image network.
        images_rgb: the sample's (H, W, 3) uint8 RGB images, in camera order.
        results: their superpixels, in the same order.
        table: the sample's unified id space (SLIC: per-camera offsets; semantic: shared classes).
        align_corners: the upsampling convention of the 2D head.

    Returns:
        (M, E) float32, row m = mean upsampled teacher feature over every pixel of id m in every view
        (a zero row for an id without pixels).
    """
    id_maps = [image_id_map(result, table, c) for c, result in enumerate(results)]
    with torch.no_grad():
        pooled = sample_pooled_features(teacher, images_rgb, id_maps, len(table), align_corners=align_corners)
    return pooled.features.cpu().numpy()
