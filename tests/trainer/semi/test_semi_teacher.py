"""The mean teacher: exact EMA numbers on a tiny module (buffers untouched), pseudo-label thresholding."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from superflow.trainer.semi.teacher import consistency_mse, ema_update, make_teacher, pseudo_labels


def _tiny() -> nn.Module:
    module = nn.Sequential(nn.Linear(2, 1), nn.BatchNorm1d(1))
    with torch.no_grad():
        module[0].weight.copy_(torch.tensor([[1.0, 2.0]]))
        module[0].bias.fill_(0.5)
    return module


def test_teacher_starts_as_an_exact_copy_without_gradients() -> None:
    student = _tiny()
    teacher = make_teacher(student)
    for (name, s), (_, t) in zip(student.state_dict().items(), teacher.state_dict().items()):
        assert torch.equal(s, t), name
    assert not any(p.requires_grad for p in teacher.parameters())
    assert all(p.requires_grad for p in student.parameters())


def test_ema_update_exact_numbers_and_buffers_untouched() -> None:
    student = _tiny()
    teacher = make_teacher(student)
    with torch.no_grad():
        student[0].weight.copy_(torch.tensor([[3.0, -2.0]]))
        student[0].bias.fill_(1.5)
        student[1].running_mean.fill_(7.0)
        student[1].running_var.fill_(9.0)
        teacher[1].running_mean.fill_(-1.0)
    ema_update(teacher, student, 0.01)
    # 0.99 * teacher + 0.01 * student
    assert torch.allclose(teacher[0].weight, torch.tensor([[0.99 * 1 + 0.01 * 3, 0.99 * 2 + 0.01 * -2]]), atol=0, rtol=1e-6)
    assert torch.allclose(teacher[0].bias, torch.tensor([0.99 * 0.5 + 0.01 * 1.5]), atol=0, rtol=1e-6)
    assert torch.allclose(teacher[1].weight, torch.ones(1)) and torch.allclose(teacher[1].bias, torch.zeros(1))
    assert teacher[1].running_mean.item() == -1.0 and teacher[1].running_var.item() == 1.0
    assert int(teacher[1].num_batches_tracked) == 0
    # a second step compounds: t2 = 0.99 * t1 + 0.01 * s
    ema_update(teacher, student, 0.01)
    t1 = 0.99 * 0.5 + 0.01 * 1.5
    assert teacher[0].bias.item() == pytest.approx(0.99 * t1 + 0.01 * 1.5, rel=1e-6)
    # the student is never moved by the update
    assert student[0].bias.item() == 1.5


def test_ema_refuses_mismatched_modules() -> None:
    with pytest.raises(ValueError, match="no student counterpart"):
        ema_update(nn.Linear(2, 2), nn.Sequential(nn.Linear(2, 2)), 0.01)


def test_pseudo_labels_keep_only_confident_points() -> None:
    # softmax of [log 0.96, log 0.04] = [0.96, 0.04]; of [0, 0] = 0.5 each; of [log .1, log .9] = 0.9 for class 2
    logits = torch.log(torch.tensor([[0.96, 0.04], [0.5, 0.5], [0.1, 0.9], [0.03, 0.97], [0.06, 0.94]]))
    labels, confidence = pseudo_labels(logits, 0.95)
    assert labels.tolist() == [1, 0, 0, 2, 0]  # label ids are column + 1; 0 = ignore
    assert confidence.tolist() == pytest.approx([0.96, 0.5, 0.9, 0.97, 0.94], abs=1e-6)
    assert pseudo_labels(logits, 0.9)[0].tolist() == [1, 0, 2, 2, 2]


def test_consistency_is_the_mean_over_points_and_classes() -> None:
    s = torch.tensor([[0.0, 0.0], [2.0, 0.0]])
    t = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    p = torch.softmax(torch.tensor([2.0, 0.0]), 0)
    expected = ((p[0] - 0.5) ** 2 + (p[1] - 0.5) ** 2) / 4  # 2 points x 2 classes
    assert consistency_mse(s, t).item() == pytest.approx(float(expected), rel=1e-6)
