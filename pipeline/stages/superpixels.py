"""Stage `superpixels`: each camera image, decoded once, is segmented and run through the teacher.

Both 2D networks of the method read the image here, so no later stage decodes it again: the
superpixel backend gives the per-camera superpixels (Section 4.1), and the frozen teacher gives its
feature maps. The maps are summed over each camera's superpixels here, at once, and only those sums
are stored (`SegmentFeatures`, a few hundred rows a camera instead of a map per camera, the
largest intermediate a run had); `features` adds them into the ids that `unify` settles. The backend
and the teacher are built by the run's input side (`superflow.pipeline.run.model_inputs`) from the
config slice `dataset.cameras`, `superpixels` and `features.teacher`; with `features.align_corners`,
the upsampling convention of the sums, it is this stage's fingerprint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.records import CameraImages
from superflow.pipeline.superpixels.result import SuperpixelResult

if TYPE_CHECKING:  # the teacher (and torch) is imported on the worker, by the input side
    from superflow.pipeline.teachers.base import Teacher


class Segmenter(Protocol):
    """A superpixel backend as the stage sees it (`superflow.pipeline.superpixels.backends.make_segmenter`)."""

    @property
    def semantic(self) -> bool: ...

    @property
    def num_classes(self) -> int: ...

    def segment(self, images: CameraImages) -> list[SuperpixelResult]: ...


@dataclass(frozen=True)
class SampleSuperpixels:
    """A sample's superpixels: one result per camera, and the id space they live in.

    `semantic`: whether results carry classes; `num_classes`: the size K of their class id space.
    """

    results: tuple[SuperpixelResult, ...]
    semantic: bool
    num_classes: int


@dataclass(frozen=True)
class SegmentFeatures:
    """A sample's teacher features summed over each raw superpixel of each camera (before `unify`).

    sums: (R, E) float64, row r = sum over the pixels of segment r of the upsampled teacher features,
    the cameras' segments one after the other in camera order (R = their total); counts: (R,) int64
    pixels of each segment; teacher: the teacher's name.
    """

    sums: np.ndarray
    counts: np.ndarray
    teacher: str

    @property
    def feature_dim(self) -> int:
        return int(self.sums.shape[1])


@dataclass(frozen=True)
class SuperpixelSettings:
    """The stage's config slice: `cameras`, `superpixels` and `teacher` configure its unit inputs (the
    input side builds the backend and the teacher from them), so they are here for the fingerprint
    only; `align_corners` is the 2D head's upsampling convention, which the feature sums follow."""

    cameras: Any
    superpixels: Any
    teacher: Any
    align_corners: bool


def _narrow(segments: np.ndarray, n_segments: int) -> np.ndarray:
    # Superpixel maps dominate the stage outputs (read again by unify and sweeps); SLIC's ~150
    # ids per image fit 8 bits. A result's ids are 0..n-1 (checked when it was built), so the largest
    # is known without a pass over the map.
    top = n_segments - 1
    return segments.astype(np.uint8) if top < 256 else segments.astype(np.uint16) if top < 65536 else segments


def segment_feature_sums(maps: np.ndarray, results: Sequence[SuperpixelResult], teacher: str, *,
                         align_corners: bool) -> SegmentFeatures:
    """The sums of the (V, E, h, w) teacher maps, upsampled to each camera's image (bilinear, the
    2D head's `align_corners`), over that camera's superpixels (`superflow.pipeline.teachers.pooling`)."""
    import torch  # here, not at the top: the driver imports this module only to build the graph

    from superflow.pipeline.teachers.pooling import summed_features_views

    if len(maps) != len(results):
        raise StageError(f"the teacher gave {len(maps)} feature maps for {len(results)} camera images")
    sums, counts = [], []
    with torch.no_grad():
        for feature_map, result in zip(torch.from_numpy(maps), results):
            summed = summed_features_views([(feature_map, result.segments)], result.n_segments,
                                           align_corners=align_corners)
            sums.append(summed.sums.cpu().numpy())
            counts.append(summed.counts.cpu().numpy())
    return SegmentFeatures(sums=np.concatenate(sums), counts=np.concatenate(counts), teacher=teacher)


def teacher_maps(images: CameraImages, teacher: Teacher) -> np.ndarray:
    """The teacher's (V, E, h, w) float32 feature maps of the sample's cameras, in one batch."""
    import torch  # here, not at the top: the driver imports this module only to build the graph

    with torch.no_grad():
        maps = teacher(torch.stack([teacher.preprocess(image) for image in images.rgb])).cpu().numpy()
    return maps.astype(np.float32, copy=False)


def segment_sample(images: CameraImages, segmenter: Segmenter, teacher: Teacher,
                   settings: SuperpixelSettings) -> tuple[SampleSuperpixels, SegmentFeatures]:
    """The sample's superpixels and its teacher features summed over each of them."""
    maps = teacher_maps(images, teacher)
    # The teacher ran first, so a backend built on its features (feature_clusters) reuses its maps.
    results = tuple(SuperpixelResult.trusted(_narrow(r.segments, r.n_segments), r.instance_area, class_map=r.class_map,
                                             segment_class=r.segment_class) for r in segmenter.segment(images, maps))
    superpixels = SampleSuperpixels(results, bool(segmenter.semantic), int(segmenter.num_classes))
    return superpixels, segment_feature_sums(maps, results, teacher.name, align_corners=settings.align_corners)
