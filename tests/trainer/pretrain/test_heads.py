"""The point head under both `loss.normalize` modes, against the order written out by hand."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from superflow.trainer.errors import TrainerError
from superflow.trainer.pretrain.heads import PointHead


def _head(mode: str) -> PointHead:
    torch.manual_seed(0)
    return PointHead(4, 3, normalize=mode)


def test_point_mode_normalises_each_point_before_the_mean() -> None:
    head = _head("point")
    features = torch.randn(7, 4)
    ids = torch.tensor([0, 0, 0, 2, 2, -1, 0])
    q, counts = head(features, ids, 3)
    unit = F.normalize(head.proj(features), dim=1)
    expected0 = F.normalize(unit[[0, 1, 2, 6]].mean(0), dim=0)
    expected2 = F.normalize(unit[[3, 4]].mean(0), dim=0)
    torch.testing.assert_close(q, torch.stack([expected0, torch.zeros(3), expected2]))
    assert counts.tolist() == [4, 0, 2]


def test_pooled_mode_normalises_the_mean_of_raw_embeddings() -> None:
    head = _head("pooled")
    features = torch.randn(5, 4)
    ids = torch.tensor([1, 1, 0, 1, -1])
    q, _ = head(features, ids, 3)
    raw = head.proj(features)
    expected = torch.stack([F.normalize(raw[2], dim=0), F.normalize(raw[[0, 1, 3]].mean(0), dim=0), torch.zeros(3)])
    torch.testing.assert_close(q, expected)
    # The two modes differ once a superpoint holds points of different lengths.
    assert not torch.allclose(q, _head("point")(features, ids, 3)[0])


def test_unknown_mode_is_refused() -> None:
    with pytest.raises(TrainerError, match="loss.normalize"):
        PointHead(4, 3, normalize="pixel")
