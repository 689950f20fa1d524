"""The point head under every `loss.normalize` mode, against the order written out by hand."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from superflow.trainer.errors import TrainerError
from superflow.trainer.pretrain.heads import PointHead


def _head(mode: str) -> PointHead:
    torch.manual_seed(0)
    return PointHead(4, 3, normalize=mode)


def test_point_mean_normalises_each_point_and_not_the_mean() -> None:
    head = _head("point_mean")
    features = torch.randn(7, 4)
    ids = torch.tensor([0, 0, 0, 2, 2, -1, 0])
    q, counts = head(features, ids, 3)
    unit = F.normalize(head.proj(features), dim=1)
    expected = torch.stack([unit[[0, 1, 2, 6]].mean(0), torch.zeros(3), unit[[3, 4]].mean(0)])
    torch.testing.assert_close(q, expected)
    assert counts.tolist() == [4, 0, 2]
    norms = q.norm(dim=1)
    assert norms[0] < 1.0 and norms[2] < 1.0  # random directions spread: the means are short


def test_point_mean_renorm_normalises_each_point_then_the_mean() -> None:
    head = _head("point_mean_renorm")
    features = torch.randn(7, 4)
    ids = torch.tensor([0, 0, 0, 2, 2, -1, 0])
    q, counts = head(features, ids, 3)
    unit = F.normalize(head.proj(features), dim=1)
    expected0 = F.normalize(unit[[0, 1, 2, 6]].mean(0), dim=0)
    expected2 = F.normalize(unit[[3, 4]].mean(0), dim=0)
    torch.testing.assert_close(q, torch.stack([expected0, torch.zeros(3), expected2]))
    assert counts.tolist() == [4, 0, 2]


def test_mean_renorm_normalises_the_mean_of_raw_embeddings() -> None:
    head = _head("mean_renorm")
    features = torch.randn(5, 4)
    ids = torch.tensor([1, 1, 0, 1, -1])
    q, _ = head(features, ids, 3)
    raw = head.proj(features)
    expected = torch.stack([F.normalize(raw[2], dim=0), F.normalize(raw[[0, 1, 3]].mean(0), dim=0), torch.zeros(3)])
    torch.testing.assert_close(q, expected)
    # The modes differ once a superpoint holds points of different lengths and directions.
    assert not torch.allclose(q, _head("point_mean_renorm")(features, ids, 3)[0])
    assert not torch.allclose(q, _head("point_mean")(features, ids, 3)[0])


def test_unknown_mode_is_refused() -> None:
    with pytest.raises(TrainerError, match="loss.normalize"):
        PointHead(4, 3, normalize="pixel")


def test_retired_mode_names_its_replacement() -> None:
    with pytest.raises(TrainerError, match="retired name of 'point_mean_renorm'.*SLidR's order.*'point_mean'"):
        PointHead(4, 3, normalize="point")
