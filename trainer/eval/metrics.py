"""Semantic-segmentation metrics: confusion matrix, per-class IoU and mIoU (the paper's score, Sec. 5.1).

Class convention (parametrised, never hidden):

* Labels are integers in ``[0, num_classes)``. With the defaults, class 0 is "ignore" (nuScenes-lidarseg
  16 classes -> 17 ids, SemanticKITTI 19 classes -> 20 ids, after the learning map) and classes
  ``1..C-1`` are the real ones; this is the SLidR / devkit numbering in FORMATS.md.
* A point whose *target* equals ``ignore_index`` is dropped before counting. ``ignore_index`` may also
  lie outside ``[0, C)`` (mmdet3d's 0-based numbering uses ``ignore = C``) or be ``None``.
* A *prediction* of the ignore class on a real target is kept: it lands in column 0 and counts as a
  false negative of the target class, so a model cannot raise its score by predicting "ignore".
* The confusion matrix has rows = target and columns = prediction (the sklearn convention).
* `mean_iou` averages over the classes not in ``exclude`` (default ``(0,)``) and skips classes that
  appear neither in the targets nor in the predictions (NaN IoU), as the devkit and SLidR do.

IoU values are fractions in ``[0, 1]``; the paper's tables print them multiplied by 100.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

ArrayOrTensor = NDArray[np.integer] | Tensor


def _check_num_classes(num_classes: int) -> None:
    if isinstance(num_classes, bool) or not isinstance(num_classes, int) or num_classes < 1:
        raise ConfigError(f"num_classes must be a positive int; got {num_classes!r}")


def _flat_int(name: str, values: ArrayOrTensor) -> ArrayOrTensor:
    """Flatten to 1-D after checking the dtype is integral (float labels hide casting bugs)."""
    if isinstance(values, Tensor):
        if values.is_floating_point() or values.is_complex() or values.dtype == torch.bool:
            raise TrainerError(f"{name} must hold integer class ids; got dtype {values.dtype}")
        return values.reshape(-1).long()
    array = np.asarray(values)
    if not np.issubdtype(array.dtype, np.integer):
        raise TrainerError(f"{name} must hold integer class ids; got dtype {array.dtype}")
    return array.reshape(-1).astype(np.int64, copy=False)


def confusion_matrix(
    pred: ArrayOrTensor, target: ArrayOrTensor, num_classes: int, ignore_index: int | None = 0
) -> NDArray[np.int64]:
    """Count (target, prediction) pairs of one or more scans.

    Args:
        pred: (N,) or any shape, integer class ids in ``[0, num_classes)``; numpy or torch (any device:
            a torch input is counted on its device and only the (C, C) result is copied back).
        target: same shape as ``pred``; ids in ``[0, num_classes)`` or equal to ``ignore_index``.
        num_classes: C, the number of ids including the ignore class when it is one of them.
        ignore_index: target id whose points are dropped; ``None`` keeps every point.
    Returns:
        (C, C) int64, ``[i, j]`` = number of points of target class i predicted as class j.
    Raises:
        TrainerError: shapes differ, a dtype is not integral, or an id lies outside ``[0, C)``.
    """
    _check_num_classes(num_classes)
    if tuple(pred.shape) != tuple(target.shape):
        raise TrainerError(f"pred and target must have one shape; got {tuple(pred.shape)} and {tuple(target.shape)}")
    if isinstance(pred, Tensor) != isinstance(target, Tensor):
        raise TrainerError("pred and target must both be torch tensors or both numpy arrays")
    flat_pred = _flat_int("pred", pred)
    flat_target = _flat_int("target", target)
    if ignore_index is not None:
        keep = flat_target != ignore_index
        flat_pred, flat_target = flat_pred[keep], flat_target[keep]
    for name, values in (("pred", flat_pred), ("target", flat_target)):
        if values.shape[0] and (int(values.min()) < 0 or int(values.max()) >= num_classes):
            raise TrainerError(
                f"{name} ids must lie in [0, {num_classes}) (ignore_index={ignore_index}); got "
                f"[{int(values.min())}, {int(values.max())}]. Map raw labels with the dataset's learning map."
            )
    # One bincount over the pair id is O(N) and exact; the (C, C) table is tiny.
    pair = flat_target * num_classes + flat_pred
    if isinstance(pair, Tensor):
        counts = torch.bincount(pair, minlength=num_classes * num_classes).cpu().numpy()
    else:
        counts = np.bincount(pair, minlength=num_classes * num_classes)
    return counts.astype(np.int64, copy=False).reshape(num_classes, num_classes)


def _check_confusion(confusion: NDArray[np.integer]) -> NDArray[np.int64]:
    matrix = np.asarray(confusion)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or not np.issubdtype(matrix.dtype, np.integer):
        raise TrainerError(f"confusion must be a square integer (C, C) matrix; got {matrix.shape} {matrix.dtype}")
    if matrix.size and int(matrix.min()) < 0:
        raise TrainerError("confusion counts must be non-negative")
    return matrix.astype(np.int64, copy=False)


def iou_per_class(confusion: NDArray[np.integer]) -> NDArray[np.float64]:
    """Intersection over union of every class: TP / (TP + FP + FN).

    Args:
        confusion: (C, C) integer, rows = target, columns = prediction (see `confusion_matrix`).
    Returns:
        (C,) float64 in ``[0, 1]``; NaN for a class absent from both targets and predictions (its IoU is
        undefined, and counting it as 0 or 1 would bias the mean).
    """
    matrix = _check_confusion(confusion)
    tp = np.diag(matrix).astype(np.float64)
    union = matrix.sum(axis=0) + matrix.sum(axis=1) - np.diag(matrix)
    iou = np.full(matrix.shape[0], np.nan, dtype=np.float64)
    present = union > 0
    iou[present] = tp[present] / union[present]
    return iou


def mean_iou(confusion: NDArray[np.integer], *, exclude: Iterable[int] = (0,)) -> float:
    """mIoU: the mean of `iou_per_class` over the real classes, skipping undefined (NaN) ones.

    Args:
        confusion: (C, C) integer, rows = target, columns = prediction.
        exclude: class ids left out of the mean (the ignore class); ``()`` averages every class.
    Returns:
        The mean IoU in ``[0, 1]``; NaN when no kept class is defined (nothing was counted).
    """
    iou = iou_per_class(confusion)
    keep = np.ones(iou.shape[0], dtype=bool)
    for class_id in exclude:
        if not 0 <= class_id < iou.shape[0]:
            raise ConfigError(f"exclude holds class {class_id}, outside [0, {iou.shape[0]})")
        keep[class_id] = False
    kept = iou[keep]
    kept = kept[~np.isnan(kept)]
    # An explicit empty check instead of np.nanmean, which warns on an all-NaN slice.
    return float(kept.mean()) if kept.size else float("nan")


class SegmentationMeter:
    """Accumulate one confusion matrix over many scans, then read IoU / mIoU (summing counts, not means).

    Summing counts over the whole split before dividing is the benchmark's definition; averaging per-scan
    mIoUs would weight small scans as much as large ones.
    """

    def __init__(self, num_classes: int, *, ignore_index: int | None = 0) -> None:
        _check_num_classes(num_classes)
        self.num_classes = num_classes
        self.ignore_index = ignore_index
        self._confusion = np.zeros((num_classes, num_classes), dtype=np.int64)

    def update(self, pred: ArrayOrTensor, target: ArrayOrTensor) -> None:
        """Add the points of one or more scans; arguments as in `confusion_matrix`."""
        self._confusion += confusion_matrix(pred, target, self.num_classes, self.ignore_index)

    def reset(self) -> None:
        """Forget every count (start a new evaluation)."""
        self._confusion[:] = 0

    @property
    def confusion(self) -> NDArray[np.int64]:
        """(C, C) int64 counts so far, rows = target; a copy, so callers cannot corrupt the meter."""
        return self._confusion.copy()

    @property
    def num_points(self) -> int:
        """Number of non-ignored points counted so far."""
        return int(self._confusion.sum())

    def iou(self) -> NDArray[np.float64]:
        """(C,) float64 per-class IoU (NaN where undefined)."""
        return iou_per_class(self._confusion)

    def miou(self, exclude: Iterable[int] | None = None) -> float:
        """Mean IoU over the real classes; ``exclude`` defaults to the ignore class when it is an id."""
        if exclude is None:
            ignore = self.ignore_index
            exclude = (ignore,) if ignore is not None and 0 <= ignore < self.num_classes else ()
        return mean_iou(self._confusion, exclude=exclude)
