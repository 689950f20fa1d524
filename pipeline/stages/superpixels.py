"""Stage `superpixels`: each camera image, decoded once, is segmented and run through the teacher.

Both 2D networks of the method read the image here, so no later stage decodes it again: the
superpixel backend gives the per-camera superpixels (Section 4.1), and the frozen teacher gives its
feature maps, which `features` pools once `unify` has settled the sample's id space. The backend and
the teacher are built by the run's input side (`superflow.pipeline.run.model_inputs`) from the config slice
`dataset.cameras`, `superpixels` and `features.teacher`, which is this stage's fingerprint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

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
class TeacherMaps:
    """The teacher's feature maps of a sample's cameras: (V, E, h, w) float32, and the teacher's name."""

    maps: np.ndarray
    teacher: str

    @property
    def feature_dim(self) -> int:
        return int(self.maps.shape[1])


def _narrow(segments: np.ndarray, n_segments: int) -> np.ndarray:
    # Superpixel maps dominate the stage outputs (read again by unify, sweeps and features); SLIC's ~150
    # ids per image fit 8 bits. A result's ids are 0..n-1 (checked when it was built), so the largest
    # is known without a pass over the map.
    top = n_segments - 1
    return segments.astype(np.uint8) if top < 256 else segments.astype(np.uint16) if top < 65536 else segments


def segment_sample(images: CameraImages, segmenter: Segmenter, teacher: Teacher) -> tuple[SampleSuperpixels, TeacherMaps]:
    """The sample's superpixels and its teacher feature maps (all cameras in one teacher batch)."""
    import torch  # here, not at the top: the driver imports this module only to build the graph

    with torch.no_grad():
        maps = teacher(torch.stack([teacher.preprocess(image) for image in images.rgb])).cpu().numpy()
    maps = maps.astype(np.float32, copy=False)
    # The teacher ran first, so a backend built on its features (feature_clusters) reuses its maps.
    results = tuple(SuperpixelResult.trusted(_narrow(r.segments, r.n_segments), r.instance_area, class_map=r.class_map,
                                             segment_class=r.segment_class) for r in segmenter.segment(images, maps))
    superpixels = SampleSuperpixels(results, bool(segmenter.semantic), int(segmenter.num_classes))
    return superpixels, TeacherMaps(maps=maps, teacher=teacher.name)
