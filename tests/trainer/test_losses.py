"""Pretraining losses on hand-computed examples (Eq. 2, 4, 5, 6, 7 of the paper)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.losses import (
    batch_superpoint_ids,
    compact_ids,
    contrastive_loss,
    cross_sensor_temporal_loss,
    dense_to_sparse_loss,
    spatial_loss,
    superpoint_embeddings,
    superpoint_pooling,
    temporal_loss,
    valid_pairs,
)

torch.set_num_threads(1)


def test_pooling_hand_example() -> None:
    feats = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]], requires_grad=True)
    pooled, counts = superpoint_pooling(feats, torch.tensor([0, 0, -1, 3]), num_superpoints=4)
    assert pooled.tolist() == [[2.0, 3.0], [0.0, 0.0], [0.0, 0.0], [7.0, 8.0]]
    assert counts.tolist() == [2, 0, 0, 1]
    pooled.sum().backward()
    assert feats.grad is not None
    assert feats.grad[:, 0].tolist() == [0.5, 0.5, 0.0, 1.0]  # mean: 1 / count, nothing for id -1


def test_pooling_rejects_narrow_or_out_of_range_ids() -> None:
    feats = torch.zeros((2, 3))
    with pytest.raises(TrainerError, match="int64"):
        superpoint_pooling(feats, torch.tensor([0, 1], dtype=torch.int32), 2)
    with pytest.raises(TrainerError, match="compact_ids"):
        superpoint_pooling(feats, torch.tensor([0, 2]), 2)


def test_int64_ids_beyond_two_to_the_31_do_not_wrap() -> None:
    per_sample = 1 << 30  # five samples reach 4 * 2**30 + 7 > 2**31
    local = torch.tensor([7, 7, -1, 3, 7, 0])
    sample = torch.tensor([0, 4, 4, 4, 4, 2])
    ids = batch_superpoint_ids(local, sample, per_sample)
    assert ids.tolist() == [7, 4 * per_sample + 7, -1, 4 * per_sample + 3, 4 * per_sample + 7, 2 * per_sample]
    compact, unique = compact_ids(ids)
    assert unique.tolist() == [7, 2 * per_sample, 4 * per_sample + 3, 4 * per_sample + 7]
    feats = torch.arange(6, dtype=torch.float64).unsqueeze(1)
    pooled, counts = superpoint_pooling(feats, compact, unique.numel())
    assert counts.tolist() == [1, 1, 1, 2]
    assert pooled.flatten().tolist() == [0.0, 5.0, 3.0, 2.5]


def test_uint8_style_wraparound_is_impossible_at_batch_sixteen() -> None:
    ids = batch_superpoint_ids(torch.full((16,), 16), torch.arange(16), ids_per_sample=17)
    assert ids.tolist() == [16 + 17 * b for b in range(16)] and ids.dtype == torch.int64


def test_identical_orthogonal_rows_give_near_zero_loss() -> None:
    eye = torch.eye(4, dtype=torch.float64)  # float32 cannot resolve 1 + 6e-7
    loss = contrastive_loss(eye, eye.clone(), torch.ones(4, dtype=torch.bool), temperature=0.07)
    assert loss.item() == pytest.approx(math.log(1 + 3 * math.exp(-1 / 0.07)), rel=1e-4)
    assert loss.item() < 1e-5


def test_hand_computed_two_by_two() -> None:
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k = torch.tensor([[1.0, 0.0], [0.6, 0.8]])
    tau = 0.5
    # row 0: logits (1, 0.6) / tau, positive first; row 1: logits (0, 0.8) / tau, positive second
    expected = 0.5 * (math.log(1 + math.exp(-0.4 / tau)) + math.log(1 + math.exp(-0.8 / tau)))
    loss = contrastive_loss(q, k, torch.tensor([True, True]), temperature=tau)
    assert loss.item() == pytest.approx(expected, rel=1e-6)


def test_masked_rows_change_neither_value_nor_get_gradient() -> None:
    gen = torch.Generator().manual_seed(0)
    q = torch.randn((5, 8), generator=gen, requires_grad=True)
    k = torch.randn((5, 8), generator=gen)
    valid = torch.tensor([True, False, True, True, False])
    loss = contrastive_loss(q, k, valid)
    loss.backward()
    reference = contrastive_loss(q.detach()[valid], k[valid], torch.ones(3, dtype=torch.bool))
    assert loss.item() == pytest.approx(reference.item(), rel=1e-6)
    assert q.grad is not None and q.grad[~valid].abs().sum().item() == 0.0


def test_pooled_means_are_renormalised() -> None:
    gen = torch.Generator().manual_seed(1)
    q, k = torch.randn((4, 3), generator=gen), torch.randn((4, 3), generator=gen)
    valid = torch.ones(4, dtype=torch.bool)
    scale = torch.tensor([[0.1], [2.0], [5.0], [0.3]])
    assert contrastive_loss(q * scale, k, valid).item() == pytest.approx(contrastive_loss(q, k, valid).item(), rel=1e-5)


def test_per_sample_negatives_equal_the_mean_over_samples() -> None:
    gen = torch.Generator().manual_seed(2)
    q, k = torch.randn((4, 6), generator=gen), torch.randn((4, 6), generator=gen)
    valid = torch.ones(4, dtype=torch.bool)
    per_sample = contrastive_loss(q, k, valid, sample_index=torch.tensor([0, 0, 1, 1]))
    two = torch.ones(2, dtype=torch.bool)
    expected = 0.5 * (contrastive_loss(q[:2], k[:2], two) + contrastive_loss(q[2:], k[2:], two))
    assert per_sample.item() == pytest.approx(expected.item(), rel=1e-6)
    assert per_sample.item() < contrastive_loss(q, k, valid).item()  # fewer negatives, lower loss


def test_gather_negatives_without_a_process_group_is_the_local_loss() -> None:
    q, k = torch.randn((3, 4)), torch.randn((3, 4))
    valid = torch.ones(3, dtype=torch.bool)
    assert contrastive_loss(q, k, valid, gather_negatives=True).item() == contrastive_loss(q, k, valid).item()
    with pytest.raises(ConfigError):
        contrastive_loss(q, k, valid, gather_negatives=True, sample_index=torch.zeros(3, dtype=torch.int64))
    with pytest.raises(ConfigError, match="temperature"):
        contrastive_loss(q, k, valid, temperature=0.0)


def test_no_valid_row_gives_zero_that_backpropagates() -> None:
    q = torch.randn((2, 3), requires_grad=True)
    loss = contrastive_loss(q, torch.randn((2, 3)), torch.zeros(2, dtype=torch.bool))
    loss.backward()
    assert loss.item() == 0.0 and q.grad is not None and q.grad.abs().sum().item() == 0.0


def test_dense_to_sparse_identical_opposite_orthogonal() -> None:
    q = torch.tensor([[3.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    valid = torch.tensor([True, True, False])
    assert dense_to_sparse_loss(q, q.clone(), valid).item() == pytest.approx(0.0, abs=1e-7)
    assert dense_to_sparse_loss(q, -q, valid).item() == pytest.approx(2.0)
    assert dense_to_sparse_loss(q, q.flip(1), valid).item() == pytest.approx(1.0)
    # the masked third row would pull the orthogonal case away from 1 if it counted
    assert dense_to_sparse_loss(q, q.flip(1), torch.ones(3, dtype=torch.bool)).item() == pytest.approx(2.0 / 3.0)


def test_spatial_loss_is_the_mean_over_frames() -> None:
    gen = torch.Generator().manual_seed(3)
    qs = [torch.randn((m, 4), generator=gen) for m in (3, 5, 2)]
    ks = [torch.randn((m, 4), generator=gen) for m in (3, 5, 2)]
    valids = [torch.ones(m, dtype=torch.bool) for m in (3, 5, 2)]
    expected = sum(contrastive_loss(q, k, v).item() for q, k, v in zip(qs, ks, valids)) / 3
    assert spatial_loss(qs, ks, valids).item() == pytest.approx(expected, rel=1e-6)
    with pytest.raises(TrainerError):
        spatial_loss(qs, ks[:2], valids)


def test_temporal_and_cross_sensor_losses_follow_eq_6_and_7() -> None:
    # Superpoint i at t and t + dt are the same object: aligned rows give a low loss, shuffled high.
    gen = torch.Generator().manual_seed(4)
    q_t = F.normalize(torch.randn((6, 16), generator=gen), dim=1)
    q_next = q_t + 0.05 * torch.randn((6, 16), generator=gen)
    valid = valid_pairs(torch.tensor([1, 2, 3, 1, 1, 4]), torch.tensor([2, 0, 1, 1, 5, 1]))
    assert valid.tolist() == [True, False, True, True, True, True]
    aligned = temporal_loss(q_t, q_next, valid, temperature=0.1)
    shuffled = temporal_loss(q_t, q_next.roll(1, dims=0), valid, temperature=0.1)
    assert aligned.item() < 0.1 < 5.0 < shuffled.item()
    k_next = torch.randn((6, 16), generator=gen)
    assert cross_sensor_temporal_loss(q_t, k_next, valid).item() == pytest.approx(
        contrastive_loss(q_t, k_next, valid).item()
    )


def _gather_worker(rank: int, init_file: str, q_path: str, out_dir: str) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=2)
    data = torch.load(q_path)
    q = data["q"][rank].requires_grad_(True)
    k = data["k"][rank].requires_grad_(True)
    loss = contrastive_loss(q, k, data["valid"][rank], temperature=0.2, gather_negatives=True)
    loss.backward()
    torch.save({"loss": loss.detach(), "gq": q.grad, "gk": k.grad}, f"{out_dir}/rank{rank}.pt")
    dist.destroy_process_group()


def test_gather_negatives_across_two_gloo_ranks(tmp_path: Path) -> None:
    gen = torch.Generator().manual_seed(5)
    sizes = (3, 5)  # uneven on purpose: the gather pads and strips
    data = {
        "q": [torch.randn((m, 4), generator=gen) for m in sizes],
        "k": [torch.randn((m, 4), generator=gen) for m in sizes],
        "valid": [torch.tensor([True, False, True]), torch.tensor([True, True, True, False, True])],
    }
    torch.save(data, tmp_path / "data.pt")
    torch.multiprocessing.spawn(
        _gather_worker, args=(str(tmp_path / "init"), str(tmp_path / "data.pt"), str(tmp_path)), nprocs=2
    )
    keys = [F.normalize(k[v], dim=1) for k, v in zip(data["k"], data["valid"])]
    starts = (0, keys[0].shape[0])
    for rank in (0, 1):
        got = torch.load(tmp_path / f"rank{rank}.pt")
        q = data["q"][rank].clone().requires_grad_(True)
        k_local = data["k"][rank].clone().requires_grad_(True)
        parts = [F.normalize(k_local[data["valid"][r]], dim=1) if r == rank else keys[r] for r in (0, 1)]
        qv = F.normalize(q[data["valid"][rank]], dim=1)
        targets = torch.arange(qv.shape[0]) + starts[rank]
        expected = F.cross_entropy(qv @ torch.cat(parts).T / 0.2, targets)
        expected.backward()
        torch.testing.assert_close(got["loss"], expected.detach())
        torch.testing.assert_close(got["gq"], q.grad)
        torch.testing.assert_close(got["gk"], k_local.grad)


# --- loss.normalize: where the point embeddings are normalised ------------------------------------
def _two_superpoints() -> tuple[torch.Tensor, torch.Tensor]:
    """Superpoint 0: a long (3, 0) and a short (0, 1) point; superpoint 1: (0, 2); one point in none."""
    points = torch.tensor([[3.0, 0.0], [0.0, 1.0], [0.0, 2.0], [5.0, 5.0]])
    return points, torch.tensor([0, 0, 1, -1])


def test_point_mean_averages_unit_vectors_and_keeps_the_mean_short() -> None:
    points, ids = _two_superpoints()
    q, counts = superpoint_embeddings(points, ids, 3, normalize="point_mean")
    # SLidR's order: mean of (1, 0) and (0, 1) = (0.5, 0.5), left so (norm 0.71, not 1).
    torch.testing.assert_close(q, torch.tensor([[0.5, 0.5], [0.0, 1.0], [0.0, 0.0]]))
    assert counts.tolist() == [2, 1, 0]


def test_point_mean_renorm_renormalises_the_mean_of_unit_vectors() -> None:
    points, ids = _two_superpoints()
    q, counts = superpoint_embeddings(points, ids, 3, normalize="point_mean_renorm")
    # (0.5, 0.5) re-normalised to (1, 1) / sqrt 2: both points weigh alike.
    half = 2.0 ** -0.5
    torch.testing.assert_close(q, torch.tensor([[half, half], [0.0, 1.0], [0.0, 0.0]]))
    assert counts.tolist() == [2, 1, 0]


def test_mean_renorm_lets_the_longer_point_dominate() -> None:
    points, ids = _two_superpoints()
    q, _ = superpoint_embeddings(points, ids, 3, normalize="mean_renorm")
    # mean of (3, 0) and (0, 1) = (1.5, 0.5) -> (3, 1) / sqrt 10.
    torch.testing.assert_close(q[0], torch.tensor([3.0, 1.0]) / 10.0**0.5)
    torch.testing.assert_close(q[1:], torch.tensor([[0.0, 1.0], [0.0, 0.0]]))


@pytest.mark.parametrize(
    ("mode", "first"),
    [
        ("point_mean", torch.tensor([0.5, 0.5])),
        ("point_mean_renorm", torch.tensor([1.0, 1.0]) / 2**0.5),
        ("mean_renorm", torch.tensor([3.0, 1.0]) / 10**0.5),
    ],
)
def test_each_mode_gives_a_known_spatial_loss(mode: str, first: torch.Tensor) -> None:
    points, ids = _two_superpoints()
    keys = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    valid = torch.tensor([True, True])
    q, _ = superpoint_embeddings(points, ids, 2, normalize=mode)
    # Eq. 2 by hand on the rows as given: row 0 logits <q0, k> / tau, row 1 logits (0, 1) / tau.
    tau = 0.5
    row0 = -torch.log_softmax(first @ keys.T / tau, dim=0)[0]
    row1 = -torch.log_softmax(torch.tensor([0.0, 1.0]) / tau, dim=0)[1]
    torch.testing.assert_close(contrastive_loss(q, keys, valid, tau, normalize=False), (row0 + row1) / 2)


def test_a_short_mean_acts_as_a_higher_temperature() -> None:
    # Rows of norm r at tau give exactly the loss of the unit rows at tau / r (point_mean vs renorm).
    torch.manual_seed(0)
    unit = F.normalize(torch.randn(6, 4), dim=1)
    keys = F.normalize(torch.randn(6, 4), dim=1)
    valid = torch.ones(6, dtype=torch.bool)
    short = contrastive_loss(0.5 * unit, keys, valid, 0.07, normalize=False)
    torch.testing.assert_close(short, contrastive_loss(unit, keys, valid, 0.14, normalize=False))
    assert not torch.isclose(short, contrastive_loss(unit, keys, valid, 0.07, normalize=False))


def test_d2s_compares_directions_of_short_means() -> None:
    # point_mean rows of norm 0.5 in the same direction: a cosine says "same" (0); the raw dot would
    # still charge 1 - 0.25 (what the objective avoids by normalising, docs/LOSSES.md section 2).
    q = torch.tensor([[0.5, 0.0], [0.0, 0.5]])
    valid = torch.ones(2, dtype=torch.bool)
    assert dense_to_sparse_loss(q, q.clone(), valid).item() == pytest.approx(0.0, abs=1e-7)
    assert dense_to_sparse_loss(q, q.clone(), valid, normalize=False).item() == pytest.approx(0.75)


def test_unknown_normalisation_is_refused() -> None:
    points, ids = _two_superpoints()
    with pytest.raises(TrainerError, match="loss.normalize must be one of point_mean, point_mean_renorm, mean_renorm"):
        superpoint_embeddings(points, ids, 2, normalize="pixel")


@pytest.mark.parametrize(("old", "new"), [("point", "point_mean_renorm"), ("pooled", "mean_renorm")])
def test_retired_normalisation_names_say_their_new_name(old: str, new: str) -> None:
    points, ids = _two_superpoints()
    with pytest.raises(TrainerError, match=f"'{old}' is the retired name of '{new}'"):
        superpoint_embeddings(points, ids, 2, normalize=old)
