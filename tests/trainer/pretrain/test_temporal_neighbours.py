"""`loss.temporal_neighbours`: the objectives on one neighbour (the paper's two-frame row) or both.

Known answers at temperature 1 on hand-made unit embeddings of two superpoints (one sample): a pair of
frames whose rows match gives InfoNCE A = log(1 + e^-1) per row, a pair whose rows are swapped gives
B = log(1 + e). The frames are built so that ITL and CTL differ between the two directions:

    frame   q        k        spatial (q vs k)   ITL (q_t vs q)   CTL (q_t vs k)
    t       I        I        A                  -                -
    t - dt  I        swap     B                  A                B
    t + dt  swap     I        B                  B                A
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch

from superflow.schemas.errors import ConfigError
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.summary import describe_data
from superflow.trainer.errors import TrainerError
from superflow.trainer.pretrain.build import build_model, resolve_for_data
from superflow.trainer.pretrain.loop import pretrain
from superflow.trainer.pretrain.model import StepEmbeddings
from superflow.trainer.pretrain.objectives import (
    cross_temporal_objective,
    intra_temporal_objective,
    spatial_objective,
    used_frames,
)
from superflow.trainer.settings import LossConfig
from tests.trainer.pretrain.pretrain_helpers import frame, tiny_config

A = math.log(1.0 + math.exp(-1.0))
B = math.log(1.0 + math.exp(1.0))
NO_FALLBACK = (torch.tensor([False]), torch.tensor([False]))
IDENTITY = torch.eye(2)
SWAP = torch.tensor([[0.0, 1.0], [1.0, 0.0]])


def hand_made_step() -> StepEmbeddings:
    def one(q: torch.Tensor, k: torch.Tensor):  # type: ignore[no-untyped-def]
        return frame(q, k, [3, 3], [5, 5], [0, 2])

    return StepEmbeddings(current=one(IDENTITY, IDENTITY), prev=one(IDENTITY, SWAP), next=one(SWAP, IDENTITY),
                          dense_q=None, dense_point_count=None)


@pytest.mark.parametrize(
    ("neighbours", "spatial", "itl", "ctl"),
    [
        ("both", (A + B + B) / 3, (B + A) / 2, (A + B) / 2),
        ("prev", (A + B) / 2, A, B),
        ("next", (A + B) / 2, B, A),
    ],
)
def test_known_answers_for_each_choice(neighbours: str, spatial: float, itl: float, ctl: float) -> None:
    emb = hand_made_step()
    config = LossConfig(temperature=1.0, temporal_neighbours=neighbours)  # type: ignore[arg-type]
    assert math.isclose(float(spatial_objective(emb, config)), spatial, rel_tol=1e-6)
    assert math.isclose(float(intra_temporal_objective(emb, NO_FALLBACK, config)), itl, rel_tol=1e-6)
    assert math.isclose(float(cross_temporal_objective(emb, NO_FALLBACK, config)), ctl, rel_tol=1e-6)


def test_one_neighbour_ignores_the_other_frame_whether_present_or_not() -> None:
    emb = hand_made_step()
    config = LossConfig(temperature=1.0, temporal_neighbours="prev")
    without_next = dataclasses.replace(emb, next=None)  # what the model gives: the frame never ran
    assert [f is emb.prev for f in used_frames(emb, config)] == [False, True]
    for objective in (intra_temporal_objective, cross_temporal_objective):
        assert float(objective(emb, NO_FALLBACK, config)) == float(objective(without_next, NO_FALLBACK, config))
    assert float(spatial_objective(emb, config)) == float(spatial_objective(without_next, config))


def test_a_fallback_on_the_used_side_leaves_nothing() -> None:
    emb = hand_made_step()
    config = LossConfig(temperature=1.0, temporal_neighbours="next")
    next_fallback = (torch.tensor([False]), torch.tensor([True]))
    assert float(intra_temporal_objective(emb, next_fallback, config)) == 0.0
    prev_fallback = (torch.tensor([True]), torch.tensor([False]))  # the unused side does not matter
    assert math.isclose(float(intra_temporal_objective(emb, prev_fallback, config)), B, rel_tol=1e-6)


def test_the_missing_picked_frame_is_named() -> None:
    emb = dataclasses.replace(hand_made_step(), prev=None)
    with pytest.raises(TrainerError, match=r"t - dt \(loss.temporal_neighbours=prev\)"):
        intra_temporal_objective(emb, NO_FALLBACK, LossConfig(temporal_neighbours="prev"))
    with pytest.raises(TrainerError, match="t - dt"):  # both needs both
        cross_temporal_objective(emb, NO_FALLBACK, LossConfig())


def test_one_neighbour_needs_the_temporal_frames() -> None:
    with pytest.raises(ConfigError, match="data.temporal=true"):
        tiny_config("loss.temporal_neighbours=next", "data.temporal=false", "loss.itl=false", "loss.ctl=false")
    with pytest.raises(ConfigError, match="temporal_neighbours"):
        tiny_config("loss.temporal_neighbours=sideways")


def test_the_unused_neighbour_never_reaches_the_backbone(semantic_data: Path) -> None:
    summary = describe_data(semantic_data)
    batch = next(iter(build_loader(semantic_data, tiny_config().data, seed=0)))
    for neighbours, expected in (("both", [batch.current, batch.prev, batch.next]),
                                 ("prev", [batch.current, batch.prev]), ("next", [batch.current, batch.next])):
        config = resolve_for_data(tiny_config(f"loss.temporal_neighbours={neighbours}"), summary)
        model = build_model(config, summary)
        clouds = model.clouds(batch)
        assert [c is f.sparse for c, f in zip(clouds, expected)] == [True] * len(expected)
        assert len(clouds) == len(expected) + 1 and clouds[-1] is batch.current.dense
        with torch.no_grad():
            emb = model(batch)
        assert (emb.prev is not None, emb.next is not None) == (neighbours != "next", neighbours != "prev")


def test_a_two_frame_run_trains_every_objective(semantic_data: Path, tmp_path: Path) -> None:
    result = pretrain(tiny_config("run.max_steps=2", "loss.temporal_neighbours=prev"), semantic_data, tmp_path / "r")
    assert result.steps == 2 and set(result.losses) == {"spatial", "d2s", "itl", "ctl", "total"}
    assert all(math.isfinite(v) for v in result.losses.values())
