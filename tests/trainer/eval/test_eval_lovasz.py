"""Lovasz-softmax against an independent slow implementation of the Lovasz extension."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.lovasz import lovasz_softmax
from superflow.trainer.eval.metrics import confusion_matrix, iou_per_class
from tests.trained_checks import TrainedCheck

torch.set_num_threads(1)


def slow_lovasz_class(errors: list[float], foreground: list[bool]) -> float:
    """Berman et al. Eq. 9 by enumeration: add the points to the mispredicted set M in decreasing error."""
    fg = {i for i, is_fg in enumerate(foreground) if is_fg}

    def jaccard_loss(mispredicted: set[int]) -> float:
        union = fg | mispredicted
        return len(mispredicted) / len(union) if union else 0.0

    order = sorted(range(len(errors)), key=lambda i: -errors[i])
    loss, mispredicted = 0.0, set()
    for i in order:
        before = jaccard_loss(mispredicted)
        mispredicted.add(i)
        loss += errors[i] * (jaccard_loss(mispredicted) - before)
    return loss


def slow_lovasz_softmax(probs: np.ndarray, labels: np.ndarray, ignore: int) -> float:
    keep = labels != ignore
    probs, labels = probs[keep], labels[keep]
    losses = []
    for c in sorted(set(labels.tolist())):
        fg = (labels == c).tolist()
        errors = np.abs((labels == c).astype(float) - probs[:, c]).tolist()
        losses.append(slow_lovasz_class(errors, fg))
    return float(np.mean(losses))


def test_perfect_one_hot_prediction_has_zero_loss() -> None:
    labels = torch.tensor([1, 2, 3, 1, 0, 2])
    probs = torch.nn.functional.one_hot(labels, 4).double()
    assert lovasz_softmax(probs, labels).item() == 0.0


def test_binary_example_by_hand() -> None:
    # Class 1 (foreground) at points a, b; class 2 at c. p(class 1) = 0.8, 0.3, 0.4.
    # Class 1 errors: a 0.2, b 0.7, c 0.4 -> order b, c, a; Delta_J of {b}, {b,c}, {b,c,a} = 1/2, 2/3, 1.
    # loss_1 = 0.7 * 1/2 + 0.4 * (2/3 - 1/2) + 0.2 * (1 - 2/3) = 0.35 + 0.0667 + 0.0667 = 0.48333.
    # Class 2 (foreground c), p = 0.2, 0.7, 0.6: errors a 0.2, b 0.7, c 0.4 -> order b, c, a;
    # Delta_J of {b}, {b,c}, {b,c,a} = 1/2, 1, 1, so loss_2 = 0.7 * 1/2 + 0.4 * 1/2 + 0 = 0.55.
    probs = torch.tensor([[0.0, 0.8, 0.2], [0.0, 0.3, 0.7], [0.0, 0.4, 0.6]], dtype=torch.float64)
    labels = torch.tensor([1, 1, 2])
    assert lovasz_softmax(probs, labels).item() == pytest.approx((0.35 + 0.4 / 6 + 0.2 / 3 + 0.55) / 2)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_matches_slow_enumeration(seed: int) -> None:
    rng = np.random.default_rng(seed)
    probs = rng.dirichlet(np.ones(5), size=40)
    labels = rng.integers(0, 5, 40)
    expected = slow_lovasz_softmax(probs, labels, ignore=0)
    actual = lovasz_softmax(torch.from_numpy(probs), torch.from_numpy(labels), ignore_index=0)
    assert actual.item() == pytest.approx(expected, rel=1e-10)


def test_hard_prediction_gives_one_minus_iou() -> None:
    # The Lovasz extension equals the set function at 0/1 points: the mean of 1 - IoU over present classes.
    rng = np.random.default_rng(7)
    labels = rng.integers(0, 6, 200)
    pred = np.where(rng.random(200) < 0.6, labels, rng.integers(1, 6, 200))
    probs = torch.nn.functional.one_hot(torch.from_numpy(pred), 6).double()
    iou = iou_per_class(confusion_matrix(pred, labels, 6))
    present = np.unique(labels[labels != 0])
    expected = float(np.mean(1.0 - iou[present]))
    assert lovasz_softmax(probs, torch.from_numpy(labels)).item() == pytest.approx(expected)


def one_gradient_step(seed: int = 0) -> tuple[float, float]:
    """Lovasz-softmax of random logits before and after one gradient step of size 5 on the logits."""
    torch.manual_seed(seed)
    logits = torch.randn(64, 4, requires_grad=True)
    labels = torch.randint(1, 4, (64,))
    loss = lovasz_softmax(logits.softmax(dim=1), labels)
    loss.backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0
    with torch.no_grad():
        stepped = logits - 5.0 * logits.grad
    return loss.item(), lovasz_softmax(stepped.softmax(dim=1), labels).item()


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """The step's drop, 0.0026 under every kernel x thread setting (`benchmarks/trained_tests_matrix.py`)."""
    before, after = one_gradient_step(seed)
    return [TrainedCheck("Lovasz drop in one step", before - after, 0.0, above=True)]


def test_gradients_flow_and_lower_the_loss() -> None:
    before, after = one_gradient_step()
    assert after < before


def test_ignore_only_and_class_selection() -> None:
    probs = torch.full((3, 3), 1 / 3, requires_grad=True)
    zero = lovasz_softmax(probs, torch.zeros(3, dtype=torch.long))
    assert zero.item() == 0.0 and zero.requires_grad
    labels = torch.tensor([1, 1, 0])
    only_present = lovasz_softmax(probs, labels)
    every_class = lovasz_softmax(probs, labels, classes="all")  # class 2 is absent: its max error counts
    assert every_class.item() == pytest.approx((only_present.item() + 1 / 3) / 2)
    assert lovasz_softmax(probs, labels, classes=[1]).item() == pytest.approx(only_present.item())
    with pytest.raises(ConfigError):
        lovasz_softmax(probs, labels, classes="some")
    with pytest.raises(TrainerError):
        lovasz_softmax(probs, torch.tensor([1, 5, 0]))
