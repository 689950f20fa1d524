"""Stage `features`: the teacher's feature maps pooled over each unified superpixel.

The paper's 2D head (a 1x1 convolution, then bilinear upsampling) is linear, so the mean of the head's
output over a superpixel equals the head applied to the superpixel's mean of the *upsampled teacher
features*. That mean is what we store (`docs/FEATURES.md` gives the math and the departures): the
trainer's 2D side then is one (M, E) x (E, C) matmul, and no image or 2D network is touched in the loop.
The teacher ran in the superpixels stage, on the images it decoded; this stage only pools.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.stages.superpixels import SampleSuperpixels, TeacherMaps
from superflow.pipeline.stages.unify import Superpoints, image_id_map


@dataclass(frozen=True)
class SampleFeatures:
    """pooled: (M, E) float16, row m = mean upsampled teacher feature over every pixel of id m in
    every view (a zero row for an id without pixels); teacher: the teacher's name."""

    pooled: np.ndarray
    teacher: str

    @property
    def feature_dim(self) -> int:
        return int(self.pooled.shape[1])


@dataclass(frozen=True)
class FeatureSettings:
    """align_corners: the bilinear-upsampling convention of the 2D head (`features.align_corners`)."""

    align_corners: bool


def pool_features(superpixels: SampleSuperpixels, superpoints: Superpoints, teacher_maps: TeacherMaps,
                  settings: FeatureSettings) -> SampleFeatures:
    """The sample's teacher features averaged over each of its unified superpixels."""
    import torch  # here, not at the top: the driver imports this module only to build the graph

    from superflow.pipeline.teachers.pooling import pooled_features_views

    id_maps = [image_id_map(result, ids) for result, ids in zip(superpixels.results, superpoints.segment_superpixel)]
    with torch.no_grad():
        pooled = pooled_features_views(list(zip(torch.from_numpy(teacher_maps.maps), id_maps)), len(superpoints.table),
                                       align_corners=settings.align_corners)
    return SampleFeatures(pooled=pooled.features.cpu().numpy().astype(np.float16), teacher=teacher_maps.teacher)
