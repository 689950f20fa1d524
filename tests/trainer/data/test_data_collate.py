"""Collation: offsets, batch-global superpoint ids that index the right pooled rows, feature layout."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from data_fixtures import SWEEP_LAG_S, Fixture, write_fixture
from superflow.trainer.data.batch import CloudBatch, FrameBatch
from superflow.trainer.data.config import AugmentConfig, DataConfig
from superflow.trainer.data.loader import build_loader

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def slic(tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    return write_fixture(tmp_path_factory.mktemp("slic"), np.random.default_rng(2), shard_sizes=(4, 4))


@pytest.fixture(scope="module")
def semantic(tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    return write_fixture(tmp_path_factory.mktemp("semantic"), np.random.default_rng(3), shard_sizes=(6,),
                         semantic_classes=5, scene_length=3)


def _batches(fx: Fixture, **overrides: object) -> list:
    config = DataConfig(**{"batch_size": 3, "num_workers": 0, "shuffle_buffer": 4,
                           "augment": AugmentConfig.off(), **overrides})  # type: ignore[arg-type]
    return list(build_loader(fx.root, config, seed=0))


def _check_cloud_ids(cloud: CloudBatch, frame: FrameBatch, fx: Fixture, *, dense: bool) -> None:
    assert cloud.superpoint.dtype == torch.int64 and cloud.offsets.dtype == torch.int64
    assert cloud.features.shape == (cloud.xyz.shape[0], 2) and cloud.features.dtype == torch.float32
    for b, token in enumerate(frame.sample_tokens):
        truth = fx.samples[token]
        rows = slice(int(cloud.offsets[b]), int(cloud.offsets[b + 1]))
        ids = cloud.superpoint[rows]
        if not dense:  # the fixture's keyframe ids, shifted by the running sum of M_i
            local = truth.superpoint
            np.testing.assert_array_equal(
                ids.numpy(), np.where(local >= 0, local + int(frame.superpixel_offsets[b]), -1)
            )
        lo, hi = int(frame.superpixel_offsets[b]), int(frame.superpixel_offsets[b + 1])
        valid = ids >= 0
        assert torch.all((ids[valid] >= lo) & (ids[valid] < hi))  # ids stay inside their own sample
        # A point's superpoint row is the shard's features row of that sample and local id.
        expected = truth.pooled[ids[valid].numpy() - lo].astype(np.float32)
        np.testing.assert_array_equal(frame.pooled[ids[valid]].numpy(), expected)


def test_batch_global_ids_index_the_right_pooled_rows(slic: Fixture) -> None:
    for batch in _batches(slic):
        for frame in (batch.current, batch.prev, batch.next):
            assert frame.pooled.dtype == torch.float32
            assert frame.superpixel_offsets[-1] == frame.pooled.shape[0] == frame.class_id.shape[0]
            _check_cloud_ids(frame.sparse, frame, slic, dense=False)
            _check_cloud_ids(frame.dense, frame, slic, dense=True)
            assert torch.all(frame.dense.label == 0)
            assert frame.sparse.offsets[-1] == frame.sparse.xyz.shape[0]


def test_feature_channels(slic: Fixture) -> None:
    batch = _batches(slic)[0]
    sparse, dense = batch.current.sparse, batch.current.dense
    assert torch.all(sparse.features[:, 1] == 0)  # keyframe cloud: time lag 0
    assert torch.all((sparse.features[:, 0] >= 0) & (sparse.features[:, 0] <= 1))  # 0..255 scaled
    lags = set(np.round(dense.features[:, 1].numpy() / SWEEP_LAG_S).astype(int).tolist())
    assert lags == {0, 1, 2}


def test_semantic_ids_are_b_times_k_plus_class(semantic: Fixture) -> None:
    batch = _batches(semantic, dense=False)[0]
    for frame in (batch.current, batch.prev, batch.next):
        assert frame.superpixel_offsets.tolist() == [0, 5, 10, 15]
        assert frame.class_id.tolist() == [0, 1, 2, 3, 4] * 3
        for b, token in enumerate(frame.sample_tokens):
            rows = slice(int(frame.sparse.offsets[b]), int(frame.sparse.offsets[b + 1]))
            local = semantic.samples[token].superpoint
            ids = frame.sparse.superpoint[rows].numpy()
            np.testing.assert_array_equal(ids[local >= 0], b * 5 + local[local >= 0])
            assert np.all(ids[local < 0] == -1)


def test_without_temporal_or_dense(slic: Fixture) -> None:
    batch = _batches(slic, temporal=False, dense=False)[0]
    assert batch.prev is None and batch.next is None and batch.current.dense is None
    assert not batch.prev_is_fallback.any() and batch.prev_is_fallback.shape == (3,)
