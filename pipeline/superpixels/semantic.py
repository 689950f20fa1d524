"""Pure functions that turn a segmentation model's raw outputs into semantic superpixels.

Used by the ONNX backend and testable without a model: score maps at the model's resolution are
upsampled to the image and arg-maxed into a class map; instances come either from the model or, by
default, from the connected components of each class; each (instance, class) pair is one segment.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.superpixels.result import SuperpixelResult, relabel_contiguous, result_from_labels

logger = logging.getLogger(__name__)

# OpenCV 5's Python binding wraps at most 128 channels per image; 128 also bounds the (H, W, chunk)
# float32 buffer at ~740 MB for 1600x900 (about 100 MB for the usual 17 classes).
_CHANNEL_CHUNK = 128
_MAX_CLASSES = int(np.iinfo(np.int16).max)
_EPS = 1e-12


def upsampled_argmax(scores: np.ndarray, height: int, width: int) -> np.ndarray:
    """Class of each image pixel from low-resolution class scores.

    Scores are bilinearly upsampled (half-pixel centres, as torch's `align_corners=False`) to
    (height, width) before the argmax, so class boundaries fall between model pixels rather than on
    a blocky grid. Channels are processed in chunks to bound memory.

    Args:
        scores: (K, h, w) float class scores (logits or cosine similarities), K >= 1.
        height, width: image size H, W.

    Returns:
        (H, W) int16 class ids in 0..K-1; ties go to the lowest class id.
    """
    if scores.ndim != 3 or scores.shape[0] < 1 or scores.shape[1] < 1 or scores.shape[2] < 1:
        raise SuperpixelError(f"class scores must be (K, h, w) with K, h, w >= 1, got {scores.shape}")
    if scores.shape[0] > _MAX_CLASSES:
        raise SuperpixelError(f"{scores.shape[0]} classes do not fit the int16 class map (max {_MAX_CLASSES})")
    best = np.full((height, width), -np.inf, dtype=np.float32)
    best_class = np.zeros((height, width), dtype=np.int16)
    for start in range(0, scores.shape[0], _CHANNEL_CHUNK):
        chunk = np.ascontiguousarray(scores[start : start + _CHANNEL_CHUNK].transpose(1, 2, 0), dtype=np.float32)
        up = cv2.resize(chunk, (width, height), interpolation=cv2.INTER_LINEAR)
        up = up.reshape(height, width, -1)  # OpenCV drops the channel axis of 1-channel images
        local = up.argmax(axis=2)
        value = np.take_along_axis(up, local[..., None], axis=2)[..., 0]
        better = value > best
        best = np.where(better, value, best)
        best_class = np.where(better, (local + start).astype(np.int16), best_class)
    return best_class


def cosine_scores(embeddings: np.ndarray, text_embeddings: np.ndarray) -> np.ndarray:
    """Cosine similarity of every pixel embedding with every text-prompt embedding.

    Scoring at the model's resolution and upsampling the scores equals upsampling the L2-normalised
    embeddings bilinearly and then scoring (the dot product is linear), without the D x H x W buffer;
    only the re-normalisation of interpolated vectors is skipped.

    Args:
        embeddings: (D, h, w) float per-pixel embeddings.
        text_embeddings: (K, D) float, one row per class prompt.

    Returns:
        (K, h, w) float32 similarities in [-1, 1].
    """
    if embeddings.ndim != 3 or text_embeddings.ndim != 2 or embeddings.shape[0] != text_embeddings.shape[1]:
        raise SuperpixelError(
            f"embeddings (D, h, w) {embeddings.shape} and text embeddings (K, D) {text_embeddings.shape} "
            "must share D"
        )
    dim, h, w = embeddings.shape
    pixels = embeddings.reshape(dim, h * w).astype(np.float32, copy=False)
    pixels = pixels / np.maximum(np.linalg.norm(pixels, axis=0, keepdims=True), _EPS)
    text = text_embeddings.astype(np.float32, copy=False)
    text = text / np.maximum(np.linalg.norm(text, axis=1, keepdims=True), _EPS)
    return (text @ pixels).reshape(-1, h, w)


def components_per_class(class_map: np.ndarray) -> np.ndarray:
    """Instances as the 8-connected components of each class.

    Args:
        class_map: (H, W) integer class per pixel.

    Returns:
        (H, W) int32 instance ids, contiguous from 0, ordered by class and then by OpenCV's
        component order within a class.
    """
    if class_map.ndim != 2:
        raise SuperpixelError(f"class map must be (H, W), got {class_map.shape}")
    instances = np.empty(class_map.shape, dtype=np.int32)
    offset = 0
    for cls in np.unique(class_map):
        mask = (class_map == cls).view(np.uint8)
        count, components = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
        # Component 0 is the background of the mask (other classes), so ids 1..count-1 are ours.
        inside = mask.view(bool)
        instances[inside] = components[inside] + (offset - 1)
        offset += count - 1
    return instances


def split_instances_by_class(instance_ids: np.ndarray, class_map: np.ndarray) -> np.ndarray:
    """Segments from model instance ids: one segment per (instance id, class) pair.

    An instance that the upsampled class map crosses is split, so every segment holds one class.

    Args:
        instance_ids: (H, W) integer instance ids from the model (any values).
        class_map: (H, W) int16 class per pixel, classes in 0..K-1.

    Returns:
        (H, W) int64 pair keys (not yet contiguous; `result_from_labels` relabels them).
    """
    if instance_ids.shape != class_map.shape:
        raise SuperpixelError(f"instance ids {instance_ids.shape} and class map {class_map.shape} differ in shape")
    instances, _ = relabel_contiguous(instance_ids)
    n_classes = int(class_map.max()) + 1
    return instances.astype(np.int64) * n_classes + class_map


def semantic_result(
    scores: np.ndarray,
    height: int,
    width: int,
    instance_ids: np.ndarray | None = None,
    *,
    class_lut: np.ndarray | None = None,
) -> SuperpixelResult:
    """One image's semantic superpixels from class scores and optional model instances.

    Args:
        scores: (K, h, w) float class scores at the model's output resolution.
        height, width: image size H, W.
        instance_ids: (h', w') integer instance ids at any resolution, or None to use the
            8-connected components of each class.
        class_lut: (K,) int16 score channel -> class id (a sidecar's vocabulary folded to its
            classes), applied to the arg-max before instances are formed; None keeps channel ids.

    Returns:
        Result with class_map (H, W) int16, segments = instances, their areas and classes.
    """
    class_map = upsampled_argmax(scores, height, width)
    if class_lut is not None:
        if class_lut.shape != (scores.shape[0],):
            raise SuperpixelError(f"class table has {class_lut.shape} entries for {scores.shape[0]} score channels")
        class_map = class_lut.astype(np.int16)[class_map]
    if instance_ids is None:
        return result_from_labels(components_per_class(class_map), class_map)
    if instance_ids.ndim != 2:
        raise SuperpixelError(f"instance ids must be (h, w), got {instance_ids.shape}")
    # Relabel before resizing: OpenCV cannot resize int64, and contiguous ids fit int32.
    compact, _ = relabel_contiguous(instance_ids)
    full = cv2.resize(compact, (width, height), interpolation=cv2.INTER_NEAREST_EXACT)
    return result_from_labels(split_instances_by_class(full, class_map), class_map)
