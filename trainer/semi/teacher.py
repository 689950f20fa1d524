"""The mean teacher: an EMA of the student's parameters, its pseudo labels, and the consistency term.

After mmdet's ``MeanTeacherHook(momentum=0.01)`` as LaserMix uses it (ROBUSTNESS.md section 2):

* the teacher starts as an exact copy of the student (`make_teacher`, iteration 0);
* after every optimizer step ``teacher = (1 - m) * teacher + m * student`` over the **parameters only**;
  buffers (BatchNorm running statistics) are skipped by the update (`ema_update`). The teacher runs in
  train mode under ``no_grad`` during training, as the whole semi model does in mmdet3d, so its
  BatchNorm statistics follow the batches it sees itself;
* pseudo labels: softmax, max; a point whose confidence is below the threshold is ignored
  (`pseudo_labels`);
* consistency: the MSE between the student's and the teacher's softmax (`consistency_mse`), reduced by
  the mean over points *and* classes, i.e. torch's ``mse_loss(reduction="mean")`` as mmdet3d's
  ``MSELoss`` does, so LaserMix's weights (500 nuScenes, 200-250 SemanticKITTI) apply on the same scale.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def make_teacher(student: nn.Module) -> nn.Module:
    """A deep copy of ``student`` (parameters and buffers) with gradients off."""
    teacher = copy.deepcopy(student)
    teacher.requires_grad_(False)
    return teacher


@torch.no_grad()
def ema_update(teacher: nn.Module, student: nn.Module, momentum: float) -> None:
    """``t <- (1 - momentum) * t + momentum * s`` for every parameter; buffers are left as they are.

    Raises:
        ValueError: the two modules' parameter names differ.
    """
    student_params = dict(student.named_parameters())
    for name, param in teacher.named_parameters():
        if name not in student_params:
            raise ValueError(f"teacher parameter {name!r} has no student counterpart")
        param.mul_(1.0 - momentum).add_(student_params[name].detach(), alpha=momentum)


def pseudo_labels(teacher_logits: Tensor, threshold: float) -> tuple[Tensor, Tensor]:
    """Label ids from the teacher's logits; below-threshold points get the ignore label 0.

    Args:
        teacher_logits: (N, C) logits, column j = class j + 1.
        threshold: confidence (max softmax) a pseudo label needs.
    Returns:
        (N,) int64 label 1..C or 0 (ignore), and (N,) float confidence.
    """
    confidence, column = torch.softmax(teacher_logits.detach().float(), dim=1).max(dim=1)
    labels = torch.where(confidence >= threshold, column + 1, torch.zeros_like(column))
    return labels, confidence


def consistency_mse(student_logits: Tensor, teacher_logits: Tensor) -> Tensor:
    """Mean-teacher term: mean over points and classes of (softmax(student) - softmax(teacher))^2."""
    return F.mse_loss(torch.softmax(student_logits, dim=1), torch.softmax(teacher_logits.detach(), dim=1))
