"""Confusion matrix, IoU and mIoU against a hand-computed example and sklearn."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.metrics import confusion_matrix as sk_confusion_matrix

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.metrics import SegmentationMeter, confusion_matrix, iou_per_class, mean_iou

torch.set_num_threads(1)

# 4 ids: 0 = ignore, 1..3 real. Points:   t: 0 1 1 1 2 2 3 3 3 0
#                                         p: 1 1 1 2 2 0 3 1 3 3
TARGET = np.array([0, 1, 1, 1, 2, 2, 3, 3, 3, 0])
PRED = np.array([1, 1, 1, 2, 2, 0, 3, 1, 3, 3])
HAND = np.array(
    [
        [0, 0, 0, 0],  # target 0 is ignored: its points are dropped
        [0, 2, 1, 0],  # class 1: 2 right, 1 predicted as 2
        [1, 0, 1, 0],  # class 2: 1 predicted as ignore (counts against class 2), 1 right
        [0, 1, 0, 2],  # class 3: 1 predicted as 1, 2 right
    ]
)


def test_confusion_matrix_by_hand() -> None:
    assert np.array_equal(confusion_matrix(PRED, TARGET, 4), HAND)
    assert confusion_matrix(PRED, TARGET, 4).dtype == np.int64


def test_iou_and_miou_by_hand() -> None:
    iou = iou_per_class(HAND)
    # class 1: TP 2, FP 1 (a class-3 point), FN 1 -> 2/4; class 2: TP 1, FP 1, FN 1 -> 1/3;
    # class 3: TP 2, FP 0, FN 1 -> 2/3; class 0: only predicted (FP 1), never a target -> 0.
    assert np.allclose(iou, [0.0, 0.5, 1 / 3, 2 / 3])
    assert mean_iou(HAND) == pytest.approx((0.5 + 1 / 3 + 2 / 3) / 3)
    assert mean_iou(HAND, exclude=()) == pytest.approx((0.0 + 0.5 + 1 / 3 + 2 / 3) / 4)


def test_absent_class_is_nan_and_skipped() -> None:
    confusion = np.zeros((4, 4), dtype=np.int64)
    confusion[1, 1] = 5
    confusion[2, 1] = 5
    iou = iou_per_class(confusion)
    assert np.isnan(iou[3]) and np.isnan(iou[0])
    assert mean_iou(confusion) == pytest.approx((0.5 + 0.0) / 2)
    assert np.isnan(mean_iou(np.zeros((3, 3), dtype=np.int64)))


def test_torch_input_and_other_ignore_conventions() -> None:
    torch_confusion = confusion_matrix(torch.from_numpy(PRED), torch.from_numpy(TARGET), 4)
    assert np.array_equal(torch_confusion, HAND)
    # mmdet3d style: 0-based real classes, ignore = C.
    target = np.array([0, 1, 3, 2, 3])
    pred = np.array([0, 1, 0, 2, 2])
    assert confusion_matrix(pred, target, 3, ignore_index=3).sum() == 3
    assert confusion_matrix(pred[:4], np.array([0, 1, 2, 2]), 3, ignore_index=None).sum() == 4


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_sklearn_on_random_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    target = rng.integers(0, 17, 5000)
    pred = rng.integers(0, 17, 5000)
    keep = target != 0
    expected = sk_confusion_matrix(target[keep], pred[keep], labels=np.arange(17))
    assert np.array_equal(confusion_matrix(pred, target, 17), expected)


def test_meter_accumulates_counts_not_means() -> None:
    meter = SegmentationMeter(4)
    meter.update(PRED[:5], TARGET[:5])
    meter.update(torch.from_numpy(PRED[5:]), torch.from_numpy(TARGET[5:]))
    assert np.array_equal(meter.confusion, HAND)
    assert meter.num_points == 8
    assert meter.miou() == pytest.approx(mean_iou(HAND))
    assert np.allclose(meter.iou(), iou_per_class(HAND))
    meter.confusion[:] = 99  # a copy: the meter is unchanged
    assert meter.num_points == 8
    meter.reset()
    assert meter.num_points == 0


def test_bad_inputs_raise() -> None:
    with pytest.raises(TrainerError, match="one shape"):
        confusion_matrix(PRED[:3], TARGET, 4)
    with pytest.raises(TrainerError, match="integer"):
        confusion_matrix(PRED.astype(float), TARGET, 4)
    with pytest.raises(TrainerError, match=r"\[0, 3\)"):
        confusion_matrix(PRED, TARGET, 3)
    with pytest.raises(ConfigError):
        confusion_matrix(PRED, TARGET, 0)
    with pytest.raises(ConfigError):
        mean_iou(HAND, exclude=(7,))
    with pytest.raises(TrainerError):
        iou_per_class(np.zeros((2, 3), dtype=np.int64))
