"""Stage `features`: the teacher's features pooled over each unified superpixel.

The paper's 2D head (a 1x1 convolution, then bilinear upsampling) is linear, so the mean of the head's
output over a superpixel equals the head applied to the superpixel's mean of the *upsampled teacher
features*. That mean is what we store (`docs/FEATURES.md` gives the math and the departures): the
trainer's 2D side then is one (M, E) x (E, C) matmul, and no image or 2D network is touched in the loop.

The pooling is split at its one sum. The superpixels stage, which ran the teacher on the images it
decoded, sums the upsampled features over each camera's raw superpixels (`segment_feature_sums`
there), so teacher maps are never stored; this stage adds the raw superpixels' sums into the unified
ids of `unify` and divides by the pixel counts. A sum of sums is the sum: the result is the pooling
over the unified id maps up to the order of float64 additions, far below the stored float16.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.stages.superpixels import SegmentFeatures
from superflow.pipeline.stages.unify import Superpoints


@dataclass(frozen=True)
class SampleFeatures:
    """pooled: (M, E) float16, row m = mean upsampled teacher feature over every pixel of id m in
    every view (a zero row for an id without pixels); teacher: the teacher's name."""

    pooled: np.ndarray
    teacher: str

    @property
    def feature_dim(self) -> int:
        return int(self.pooled.shape[1])


def pool_features(superpoints: Superpoints, segment_features: SegmentFeatures) -> SampleFeatures:
    """The sample's teacher features averaged over each of its unified superpixels: the raw
    superpixels' sums added into their unified ids (`Superpoints.segment_superpixel`; -1: none)."""
    ids = np.concatenate([np.asarray(i, dtype=np.int64) for i in superpoints.segment_superpixel])
    if ids.shape[0] != segment_features.sums.shape[0]:
        raise StageError(f"unify mapped {ids.shape[0]} raw superpixels but the superpixels stage summed features "
                         f"over {segment_features.sums.shape[0]}; re-run from the superpixels stage")
    keep = ids >= 0
    num_ids = len(superpoints.table)
    sums = np.zeros((num_ids, segment_features.feature_dim), dtype=np.float64)
    np.add.at(sums, ids[keep], segment_features.sums[keep])
    counts = np.bincount(ids[keep], weights=segment_features.counts[keep], minlength=num_ids).astype(np.int64)
    pooled = (sums / np.maximum(counts, 1)[:, None].astype(np.float64)).astype(np.float32)
    return SampleFeatures(pooled=pooled.astype(np.float16), teacher=segment_features.teacher)
