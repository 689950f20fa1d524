"""The per-image result every superpixel backend returns, the backend Protocol, and id helpers.

A result is one image's partition: `segments[v, u]` is the superpixel id of pixel (row v, column u),
ids run 0..n-1 within the image and every pixel has one. Offsetting ids per camera or per sample is
the stage's business, not the backend's. Semantic backends also give a class per pixel and per segment;
each segment holds exactly one class, so `segment_class[segments] == class_map` everywhere.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from superflow.pipeline.base.errors import SuperpixelError

logger = logging.getLogger(__name__)

# A dense lookup table beats np.unique's sort when ids are non-negative and not much larger than the
# number of pixels; beyond this ratio the table would waste memory.
_LUT_MAX_RATIO = 4


@dataclass(frozen=True)
class SuperpixelResult:
    """One image's superpixels.

    Attributes:
        segments: (H, W) int32, superpixel id per pixel, contiguous ids 0..n-1, all pixels labelled
            (a result rebuilt by `trusted` keeps the unsigned dtype it was stored in: uint8 or uint16).
        instance_area: (n,) int64, pixel count of each segment (`np.bincount(segments.ravel())`).
        class_map: (H, W) int16 class id per pixel, or None for class-agnostic backends (SLIC).
        segment_class: (n,) int16 class of each segment, or None for class-agnostic backends.
    """

    segments: np.ndarray
    instance_area: np.ndarray
    class_map: np.ndarray | None = None
    segment_class: np.ndarray | None = None

    def __post_init__(self) -> None:
        _check_array("segments", self.segments, np.int32, 2)
        _check_array("instance_area", self.instance_area, np.int64, 1)
        n = self.instance_area.shape[0]
        if self.segments.size == 0:
            raise SuperpixelError("segments is empty; a superpixel result needs at least one pixel")
        lo, hi = int(self.segments.min()), int(self.segments.max())
        if lo != 0 or hi != n - 1:
            raise SuperpixelError(
                f"segment ids span {lo}..{hi} but instance_area has {n} entries; ids must be "
                "contiguous 0..n-1 (build results with result_from_labels)"
            )
        # O(n) checks that catch an unused id or areas that do not add up to the image.
        if int(self.instance_area.min()) < 1 or int(self.instance_area.sum()) != self.segments.size:
            raise SuperpixelError(
                "instance_area must hold the positive pixel count of every segment id, summing to "
                f"{self.segments.size} pixels; got min {self.instance_area.min()} sum {self.instance_area.sum()} "
                "(ids must be contiguous: build results with result_from_labels)"
            )
        if (self.class_map is None) != (self.segment_class is None):
            raise SuperpixelError("class_map and segment_class must both be given or both be None")
        if self.class_map is not None and self.segment_class is not None:
            _check_array("class_map", self.class_map, np.int16, 2)
            _check_array("segment_class", self.segment_class, np.int16, 1)
            if self.class_map.shape != self.segments.shape:
                raise SuperpixelError(
                    f"class_map shape {self.class_map.shape} != segments shape {self.segments.shape}"
                )
            if self.segment_class.shape[0] != n:
                raise SuperpixelError(f"segment_class has {self.segment_class.shape[0]} entries, expected {n}")

    @classmethod
    def trusted(
        cls,
        segments: np.ndarray,
        instance_area: np.ndarray,
        class_map: np.ndarray | None = None,
        segment_class: np.ndarray | None = None,
    ) -> SuperpixelResult:
        """A result from arrays already validated when first produced (read back from the stage
        store), built without `__post_init__`'s checks and without widening `segments` to int32:
        those full-image passes cost ~4 ms a sample in every stage that reads the maps back."""
        result = object.__new__(cls)
        for name, value in (("segments", segments), ("instance_area", instance_area),
                            ("class_map", class_map), ("segment_class", segment_class)):
            object.__setattr__(result, name, value)
        return result

    @property
    def n_segments(self) -> int:
        """Number of superpixels n in this image."""
        return int(self.instance_area.shape[0])

    @property
    def semantic(self) -> bool:
        """True when the result carries classes (class_map and segment_class)."""
        return self.class_map is not None


@runtime_checkable
class SuperpixelBackend(Protocol):
    """A superpixel generator: RGB image in, `SuperpixelResult` out.

    `__call__` takes one (H, W, 3) uint8 RGB image; `batch` takes several (the cameras of one sample)
    so a model backend can run them in one forward pass. Class-agnostic backends have
    `semantic == False` and return results without classes.
    """

    @property
    def name(self) -> str: ...

    @property
    def semantic(self) -> bool: ...

    def __call__(self, image_rgb: np.ndarray) -> SuperpixelResult: ...

    def batch(self, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]: ...


def _check_array(name: str, array: np.ndarray, dtype: type, ndim: int) -> None:
    if not isinstance(array, np.ndarray) or array.dtype != dtype or array.ndim != ndim:
        got = f"{type(array).__name__} {getattr(array, 'dtype', '?')} ndim={getattr(array, 'ndim', '?')}"
        raise SuperpixelError(f"{name} must be a {ndim}-D {np.dtype(dtype).name} array, got {got}")


def check_image(image_rgb: np.ndarray) -> None:
    """Raise SuperpixelError unless `image_rgb` is a non-empty (H, W, 3) uint8 array."""
    if not isinstance(image_rgb, np.ndarray) or image_rgb.dtype != np.uint8:
        raise SuperpixelError(
            f"superpixel backends take uint8 RGB images, got {getattr(image_rgb, 'dtype', type(image_rgb))}"
        )
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.shape[0] < 1 or image_rgb.shape[1] < 1:
        raise SuperpixelError(f"superpixel backends take (H, W, 3) images, got shape {image_rgb.shape}")


def relabel_contiguous(labels: np.ndarray) -> tuple[np.ndarray, int]:
    """Map arbitrary integer labels to 0..n-1, keeping their sorted order.

    Args:
        labels: any-shape integer array.

    Returns:
        (relabelled int32 array of the same shape, n = number of distinct labels).
    """
    if labels.size == 0:
        return labels.astype(np.int32), 0
    lo, hi = int(labels.min()), int(labels.max())
    if hi - lo < _LUT_MAX_RATIO * labels.size + 1024:
        shifted = (labels - lo).ravel() if lo != 0 else labels.ravel()
        present = np.bincount(shifted, minlength=hi - lo + 1) > 0
        lut = np.cumsum(present, dtype=np.int32) - 1
        return lut[shifted].reshape(labels.shape), int(present.sum())
    uniques, inverse = np.unique(labels.ravel(), return_inverse=True)
    return inverse.astype(np.int32).reshape(labels.shape), int(uniques.size)


def _segments_and_area(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous int32 ids and their int64 pixel counts; skips relabelling when ids are 0..n-1."""
    if labels.size and np.issubdtype(labels.dtype, np.integer) and int(labels.min()) == 0:
        hi = int(labels.max())
        if hi < _LUT_MAX_RATIO * labels.size + 1024:
            area = np.bincount(labels.ravel(), minlength=hi + 1).astype(np.int64)
            if area.all():
                return labels.astype(np.int32, copy=False), area
    segments, n = relabel_contiguous(labels)
    return segments, np.bincount(segments.ravel(), minlength=n).astype(np.int64)


def result_from_ids(labels: np.ndarray, n: int) -> SuperpixelResult:
    """A class-agnostic result from (H, W) int32 labels a backend made itself, expected in 0..n-1
    (refined SLIC labels only take the coarse pass's labels): when they span 0..n-1 and every id is
    used, the result holds by construction and is built from one histogram, without
    `result_from_labels`' relabelling pass and the constructor's checks (~3 ms a 1600 x 900 image).
    Ids left unused, or any other map, go through `result_from_labels`."""
    if labels.dtype == np.int32 and labels.ndim == 2 and labels.size:
        if int(labels.min()) == 0 and int(labels.max()) == n - 1:
            area = _id_counts(labels, n)
            if area.all():
                return SuperpixelResult.trusted(labels, area)
    return result_from_labels(labels)


def result_from_doubled_ids(labels: np.ndarray, n: int, shape: tuple[int, int]) -> SuperpixelResult:
    """`result_from_ids` of `labels` upsampled 2x (nearest neighbour) and cropped to `shape` (H, W),
    counted on `labels` itself: each id's area is 4x its count there, less the pixels the crop
    drops (the padding rows and columns of `slic_fast`). A quarter of the pixels to count: ~1.5 ms
    less a 1600 x 900 image.

    Args:
        labels: (h, w) int32 ids in 0..n-1, with 2h >= H and 2w >= W.
        n: the number of ids.
        shape: (H, W) of the result.
    """
    height, width = shape
    full = cv2.resize(labels, (2 * labels.shape[1], 2 * labels.shape[0]), interpolation=cv2.INTER_NEAREST_EXACT)
    segments = np.ascontiguousarray(full[:height, :width])
    if int(labels.min()) < 0 or int(labels.max()) >= n:  # not ids 0..n-1: the checked path
        return result_from_labels(segments)
    area = 4 * _id_counts(labels, n)
    for dropped in (full[height:], full[:height, width:]):
        if dropped.size:
            area -= np.bincount(dropped.ravel(), minlength=n)
    if area.all():
        return SuperpixelResult.trusted(segments, area)
    return result_from_labels(segments)


def _id_counts(labels: np.ndarray, n: int) -> np.ndarray:
    """(n,) int64 counts of int32 ids in 0..n-1. Up to 256 ids in an image of fewer than 2^24 pixels
    (so float32 counts stay exact): OpenCV's histogram of the ids as bytes, ~3x faster than
    np.bincount, which first widens the map to int64."""
    if n <= 256 and labels.size < 2**24:
        return cv2.calcHist([labels.astype(np.uint8)], [0], None, [256], [0, 256]).ravel()[:n].astype(np.int64)
    return np.bincount(labels.ravel(), minlength=n)


def result_from_labels(labels: np.ndarray, class_map: np.ndarray | None = None) -> SuperpixelResult:
    """Build a `SuperpixelResult` from any integer label map (and optionally a class map).

    Args:
        labels: (H, W) integer labels, any values; relabelled to contiguous ids in sorted order.
        class_map: (H, W) integer class per pixel, constant within each label, or None.

    Returns:
        The result; with a class map, `segment_class[i]` is the class of segment i.
    """
    segments, area = _segments_and_area(labels)
    n = area.shape[0]
    if class_map is None:
        return SuperpixelResult(segments=segments, instance_area=area)
    classes = class_map.astype(np.int16, copy=False)
    segment_class = np.zeros(n, dtype=np.int16)
    # Every pixel of a segment has the same class, so writing them all leaves that class.
    segment_class[segments.ravel()] = classes.ravel()
    return SuperpixelResult(segments=segments, instance_area=area, class_map=classes, segment_class=segment_class)
