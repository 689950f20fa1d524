"""`ShardStream` and `build_loader`: exact cover over ranks and workers, determinism, neighbours."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from data_fixtures import Fixture, write_fixture
from superflow.trainer.data.batch import TripletBatch
from superflow.trainer.data.config import AugmentConfig, DataConfig
from superflow.trainer.data.index import load_index
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.stream import ShardStream

torch.set_num_threads(1)

# 16 ok samples (divisible by ranks * batch) in shards of different sizes, scenes of 3 inside shards.
SIZES = (5, 3, 4, 4)


@pytest.fixture(scope="module")
def fixture(tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    return write_fixture(tmp_path_factory.mktemp("stream"), np.random.default_rng(0), shard_sizes=SIZES,
                         scene_length=3, quarantined=2)


def _config(**overrides: object) -> DataConfig:
    base = dict(batch_size=2, num_workers=0, shuffle_buffer=4, augment=AugmentConfig.off())
    base.update(overrides)
    return DataConfig(**base)  # type: ignore[arg-type]


def _tokens(batches: list[TripletBatch]) -> list[str]:
    return [t for b in batches for t in b.current.sample_tokens]


def test_two_ranks_two_workers_cover_every_sample_once(fixture: Fixture) -> None:
    config = _config(num_workers=2, dense=False)
    seen: list[str] = []
    for rank in range(2):
        loader = build_loader(fixture.root, config, seed=3, rank=rank, world_size=2)
        batches = list(loader)
        assert len(batches) == len(loader) == 4  # 16 samples / 2 ranks / batch 2
        assert all(len(b.current.sample_tokens) == 2 for b in batches)
        seen += _tokens(batches)
    assert Counter(seen) == Counter(fixture.ok_tokens)


def test_one_rank_no_workers_covers_every_sample_once(fixture: Fixture) -> None:
    loader = build_loader(fixture.root, _config(), seed=3)
    batches = list(loader)
    assert len(batches) == len(loader) == 8
    assert Counter(_tokens(batches)) == Counter(fixture.ok_tokens)


def test_order_depends_on_seed_and_epoch_only(fixture: Fixture) -> None:
    stream = ShardStream(fixture.root, _config(temporal=False, dense=False), seed=5)
    first = [item.current.token for item in stream]
    again = [item.current.token
             for item in ShardStream(fixture.root, _config(temporal=False, dense=False), seed=5)]
    stream.set_epoch(1)
    other = [item.current.token for item in stream]
    assert first == again
    assert other != first and sorted(other) == sorted(first)


def test_augmented_epoch_is_reproducible(fixture: Fixture) -> None:
    config = _config(augment=AugmentConfig(), dense=False)
    a = [item.current.sparse.xyz for item in ShardStream(fixture.root, config, seed=1, epoch=2)]
    b = [item.current.sparse.xyz for item in ShardStream(fixture.root, config, seed=1, epoch=2)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("drop_last", [True, False])
def test_ranks_get_equal_batch_counts_with_a_remainder(tmp_path: Path, drop_last: bool) -> None:
    fx = write_fixture(tmp_path, np.random.default_rng(1), shard_sizes=(4, 3, 2))  # 9 samples
    config = _config(batch_size=3, drop_last=drop_last, temporal=False, dense=False)
    counts, seen = [], []
    for rank in range(2):
        loader = build_loader(fx.root, config, seed=0, rank=rank, world_size=2)
        batches = list(loader)
        counts.append((len(loader), len(batches)))
        seen += _tokens(batches)
    # drop_last: 3 samples per rank (one full batch), 3 dropped; else 4 per rank (ceil(4/3) = 2 batches)
    expected = 1 if drop_last else 2
    assert counts == [(expected, expected)] * 2
    assert len(seen) == len(set(seen)) == (6 if drop_last else 8)


def test_neighbours_follow_frame_tokens_and_fall_back_at_scene_ends(fixture: Fixture) -> None:
    fallbacks = 0
    for item in ShardStream(fixture.root, _config(dense=False), seed=0):
        truth = fixture.samples[item.current.token]
        assert item.prev is not None and item.next is not None
        assert item.prev_is_fallback == (truth.prev is None)
        assert item.next_is_fallback == (truth.next is None)
        assert item.prev.token == (truth.prev or truth.token)
        assert item.next.token == (truth.next or truth.token)
        np.testing.assert_array_equal(item.prev.sparse.xyz, fixture.samples[item.prev.token].xyz)
        fallbacks += item.prev_is_fallback + item.next_is_fallback
    assert fallbacks > len(SIZES) * 2  # scene breaks inside shards give more than the shard ends


def test_batch_flags_match_items(fixture: Fixture) -> None:
    batch = next(iter(build_loader(fixture.root, _config(dense=False), seed=0)))
    for b, token in enumerate(batch.current.sample_tokens):
        assert bool(batch.prev_is_fallback[b]) == (fixture.samples[token].prev is None)
        assert bool(batch.next_is_fallback[b]) == (fixture.samples[token].next is None)


def test_quarantined_frames_are_never_streamed(fixture: Fixture) -> None:
    index = load_index(fixture.root)
    assert index.num_quarantined == 2 and index.num_samples == 16
    stream = ShardStream(fixture.root, _config(temporal=False, dense=False), seed=0)
    streamed = {item.current.token for item in stream}
    assert not streamed & set(fixture.quarantined)


def test_rank_defaults_to_torch_distributed(fixture: Fixture, monkeypatch: pytest.MonkeyPatch) -> None:
    import superflow.trainer.data.stream as stream_module

    assert ShardStream(fixture.root, _config(), seed=0).world_size == 1  # no process group: one rank
    monkeypatch.setattr(stream_module.dist, "is_initialized", lambda: True)
    monkeypatch.setattr(stream_module.dist, "get_rank", lambda: 1)
    monkeypatch.setattr(stream_module.dist, "get_world_size", lambda: 2)
    stream = ShardStream(fixture.root, _config(), seed=0)
    assert (stream.rank, stream.world_size, len(stream)) == (1, 2, 8)
    explicit = ShardStream(fixture.root, _config(), seed=0, rank=1, world_size=2)
    assert stream.worker_plan(0, 1) == explicit.worker_plan(0, 1)
