"""Objectives: each equals its loss primitive on the right rows; masks; the weighted total."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from superflow.trainer.errors import TrainerError
from superflow.trainer.losses import contrastive_loss, dense_to_sparse_loss
from superflow.trainer.pretrain.objectives import (
    cross_temporal_objective,
    dense_to_sparse_objective,
    intra_temporal_objective,
    pretrain_objectives,
    spatial_objective,
)
from superflow.trainer.settings import LossConfig
from tests.trainer.pretrain.pretrain_helpers import frame, random_step

NO_FALLBACK = (torch.tensor([False, False]), torch.tensor([False, False]))


def test_spatial_is_the_mean_of_eq5_over_frames() -> None:
    emb = random_step(0)
    cfg = LossConfig()
    expected = torch.stack([contrastive_loss(f.q, f.k, f.valid, 0.07) for f in emb.frames()]).mean()
    torch.testing.assert_close(spatial_objective(emb, cfg), expected)


def test_sample_negatives_stay_inside_the_sample() -> None:
    emb = random_step(1)
    cfg = LossConfig(negatives="sample")
    c = emb.current
    expected = contrastive_loss(c.q, c.k, c.valid, 0.07, sample_index=c.sample_index)
    only_current = dataclasses.replace(emb, prev=None, next=None)
    torch.testing.assert_close(spatial_objective(only_current, cfg), expected)


def test_d2s_uses_rows_with_points_in_both_clouds() -> None:
    emb = random_step(2)
    valid = (emb.dense_point_count > 0) & (emb.current.point_count > 0)
    expected = dense_to_sparse_loss(emb.dense_q, emb.current.q, valid)
    torch.testing.assert_close(dense_to_sparse_objective(emb, LossConfig()), expected)


def test_temporal_terms_average_both_directions_on_rows_valid_at_both_times() -> None:
    emb = random_step(3)
    c = emb.current
    both = lambda other: c.valid & other.valid  # noqa: E731
    itl = (contrastive_loss(c.q, emb.next.q, both(emb.next)) + contrastive_loss(c.q, emb.prev.q, both(emb.prev))) / 2
    ctl = (contrastive_loss(c.q, emb.next.k, both(emb.next)) + contrastive_loss(c.q, emb.prev.k, both(emb.prev))) / 2
    torch.testing.assert_close(intra_temporal_objective(emb, NO_FALLBACK, LossConfig()), itl)
    torch.testing.assert_close(cross_temporal_objective(emb, NO_FALLBACK, LossConfig()), ctl)


def test_fallback_samples_are_skipped() -> None:
    # Sample 0's next neighbour is a fallback: its rows must not change the t+dt term; sample 1 has
    # no real prev, so only the +dt direction counts.
    emb = random_step(4)
    fallback = (torch.tensor([False, True]), torch.tensor([True, False]))
    c, n = emb.current, emb.next
    keep = c.valid & n.valid & (c.sample_index == 1)
    plus = contrastive_loss(c.q, n.q, keep)
    prev_keep = c.valid & emb.prev.valid & (c.sample_index == 0)
    minus = contrastive_loss(c.q, emb.prev.q, prev_keep)
    torch.testing.assert_close(intra_temporal_objective(emb, fallback, LossConfig()), (plus + minus) / 2)
    all_fallback = (torch.tensor([True, True]), torch.tensor([True, True]))
    assert float(intra_temporal_objective(emb, all_fallback, LossConfig())) == 0.0


def test_direction_without_valid_rows_does_not_halve_the_other() -> None:
    emb = random_step(5)
    fallback = (torch.tensor([True, True]), torch.tensor([False, False]))
    c, n = emb.current, emb.next
    torch.testing.assert_close(
        intra_temporal_objective(emb, fallback, LossConfig()), contrastive_loss(c.q, n.q, c.valid & n.valid)
    )


def test_temporal_terms_refuse_frames_with_other_id_spaces() -> None:
    emb = random_step(6)
    other = frame(torch.randn(5, 8), torch.randn(5, 8), [1] * 5, [1] * 5, [0, 2, 5])
    with pytest.raises(TrainerError, match="semantic superpixel backend"):
        intra_temporal_objective(dataclasses.replace(emb, next=other), NO_FALLBACK, LossConfig())


def test_total_is_the_weighted_sum_of_switched_on_terms() -> None:
    emb = random_step(7)
    cfg = LossConfig(spatial_weight=0.5, d2s_weight=2.0, itl=False, ctl=True, ctl_weight=3.0)
    with pytest.raises(TrainerError, match="still 'auto'"):  # the loop resolves auto against the data first
        pretrain_objectives(emb, NO_FALLBACK, LossConfig())
    terms = pretrain_objectives(emb, NO_FALLBACK, cfg)
    assert terms.itl is None
    expected = 0.5 * terms.spatial + 2.0 * terms.d2s + 3.0 * terms.ctl
    torch.testing.assert_close(terms.total, expected)
    assert set(terms.values()) == {"spatial", "d2s", "ctl", "total"}


def test_no_valid_row_gives_zero_still_attached() -> None:
    emb = random_step(8)
    q = emb.current.q.clone().requires_grad_(True)
    empty = dataclasses.replace(emb.current, q=q, point_count=torch.zeros_like(emb.current.point_count))
    loss = spatial_objective(dataclasses.replace(emb, current=empty, prev=None, next=None), LossConfig())
    loss.backward()
    assert float(loss.detach()) == 0.0 and q.grad is not None


def test_point_mean_rows_reach_the_contrastive_terms_as_they_are_and_d2s_as_directions() -> None:
    # Under loss.normalize=point_mean the superpoint rows are shorter than 1: the spatial term must
    # see the raw dot products (SLidR's logits), the D2S term (Eq. 4) the cosine.
    emb = random_step(6)
    short = dataclasses.replace(emb, current=dataclasses.replace(emb.current, q=0.5 * emb.current.q),
                                prev=None, next=None, dense_q=0.25 * emb.dense_q)
    c = short.current
    raw = contrastive_loss(c.q, c.k, c.valid, 0.07, normalize=False)
    torch.testing.assert_close(spatial_objective(short, LossConfig()), raw)
    assert not torch.isclose(raw, contrastive_loss(c.q, c.k, c.valid, 0.07))
    valid = (short.dense_point_count > 0) & (c.point_count > 0)
    torch.testing.assert_close(dense_to_sparse_objective(short, LossConfig()),
                               dense_to_sparse_objective(emb, LossConfig()))
    torch.testing.assert_close(dense_to_sparse_objective(short, LossConfig()),
                               dense_to_sparse_loss(short.dense_q, c.q, valid))
