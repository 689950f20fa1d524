"""Lovasz-softmax loss (Berman, Rannen Triki, Blaschko, CVPR 2018), the IoU surrogate used with CE.

The downstream fine-tuning and linear-probing recipes of SLidR, SuperFlow and SuperFlow++ train the
segmentation head with cross-entropy + Lovasz-softmax (ANCHORS.md, "fine-tuning / linear probing").

For class c with foreground indicator ``g`` and predicted probability ``p_c``, the errors are
``m = |g - p_c|``. Sorting them in decreasing order (permutation pi), the loss is the Lovasz extension of
the Jaccard loss Delta_J (Berman et al., Eq. 8-9):

    loss_c(m) = sum_i m_pi(i) * (Delta_J({pi_1..pi_i}) - Delta_J({pi_1..pi_{i-1}})),
    Delta_J(M) = |M| / |{g = 1} union M|          (M: the set of mispredicted points)

The loss is the mean of ``loss_c`` over the selected classes. On a one-hot (hard) prediction it equals
the mean of ``1 - IoU_c``, which is why it optimises mIoU more directly than cross-entropy.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch
from torch import Tensor

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)


def lovasz_jaccard_gradient(fg_sorted: Tensor) -> Tensor:
    """Increments of Delta_J along the sorted errors: ``Delta_J(pi_1..pi_i) - Delta_J(pi_1..pi_{i-1})``.

    Args:
        fg_sorted: (P, K) float 0/1 foreground indicators, rows sorted by decreasing error per column.
    Returns:
        (P, K) float, the weights the sorted errors are multiplied by (Berman et al., Alg. 1).
    """
    total_fg = fg_sorted.sum(dim=0, keepdim=True)
    # After i points are mispredicted: |fg \ M| = total_fg - cumsum(fg), |fg u M| = total_fg + cumsum(1 - fg).
    intersection = total_fg - fg_sorted.cumsum(dim=0)
    union = total_fg + (1.0 - fg_sorted).cumsum(dim=0)
    jaccard_loss = 1.0 - intersection / union
    increments = jaccard_loss.clone()
    increments[1:] = jaccard_loss[1:] - jaccard_loss[:-1]
    return increments


def _selected_classes(
    classes: str | Sequence[int], labels: Tensor, num_classes: int, ignore_index: int | None
) -> Tensor:
    if isinstance(classes, str):
        if classes == "present":
            present = torch.zeros(num_classes, dtype=torch.bool, device=labels.device)
            present[labels] = True
            chosen = torch.nonzero(present).flatten()
        elif classes == "all":
            chosen = torch.arange(num_classes, device=labels.device)
        else:
            raise ConfigError(f"classes must be 'present', 'all' or a list of class ids; got {classes!r}")
    else:
        chosen = torch.as_tensor(list(classes), dtype=torch.long, device=labels.device)
        if chosen.numel() and (int(chosen.min()) < 0 or int(chosen.max()) >= num_classes):
            raise ConfigError(f"classes must lie in [0, {num_classes}); got {list(classes)}")
    # The ignore class is never scored, even under "all": it has no foreground once ignored points go.
    if ignore_index is not None:
        chosen = chosen[chosen != ignore_index]
    return chosen


def lovasz_softmax(
    probs: Tensor,
    labels: Tensor,
    *,
    ignore_index: int | None = 0,
    classes: str | Sequence[int] = "present",
) -> Tensor:
    """Lovasz-softmax loss of flattened per-point probabilities.

    Args:
        probs: (P, C) float class probabilities (softmax of the logits), any device; differentiable.
        labels: (P,) int64 targets in ``[0, C)`` or equal to ``ignore_index``.
        ignore_index: label whose points are dropped first (0 for the SLidR numbering, see metrics.py).
        classes: ``"present"`` (default: classes with at least one valid label, as Berman et al. and the
            peers use), ``"all"``, or explicit class ids. The ignore class is never included.
    Returns:
        Scalar tensor: the mean per-class loss; 0 (still attached to the graph) when no valid point or no
        selected class is left.
    Raises:
        TrainerError: wrong shapes or dtypes, or a label outside ``[0, C)``.
    """
    if probs.dim() != 2 or not probs.is_floating_point():
        raise TrainerError(f"probs must be (P, C) float; got {tuple(probs.shape)} {probs.dtype}")
    if labels.dim() != 1 or labels.shape[0] != probs.shape[0] or labels.is_floating_point():
        raise TrainerError(f"labels must be ({probs.shape[0]},) integer; got {tuple(labels.shape)} {labels.dtype}")
    labels = labels.long()
    if ignore_index is not None:
        keep = labels != ignore_index
        probs, labels = probs[keep], labels[keep]
    num_classes = probs.shape[1]
    if labels.numel() and (int(labels.min()) < 0 or int(labels.max()) >= num_classes):
        raise TrainerError(
            f"labels must lie in [0, {num_classes}) or equal ignore_index={ignore_index}; got "
            f"[{int(labels.min())}, {int(labels.max())}]"
        )
    chosen = _selected_classes(classes, labels, num_classes, ignore_index)
    if labels.numel() == 0 or chosen.numel() == 0:
        return probs.sum() * 0.0
    # All classes in one sort: (P, K) errors, each column sorted independently.
    fg = (labels[:, None] == chosen[None, :]).to(probs.dtype)
    errors = (fg - probs[:, chosen]).abs()
    errors_sorted, perm = torch.sort(errors, dim=0, descending=True)
    weights = lovasz_jaccard_gradient(torch.gather(fg, 0, perm))
    per_class = (errors_sorted * weights).sum(dim=0)
    return per_class.mean()
