"""Augmentation keeps the point-superpoint pairing; max_dense_sweeps cuts the dense cloud by sweep."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from data_fixtures import SWEEP_LAG_S, Fixture, write_fixture
from superflow.schemas.errors import ConfigError
from superflow.trainer.data.arrays import dense_sweep_mask
from superflow.trainer.data.augment import sample_aug_from_lidar, transform_points
from superflow.trainer.data.config import AugmentConfig, DataConfig
from superflow.trainer.data.stream import ShardStream

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> Fixture:
    return write_fixture(tmp_path_factory.mktemp("augment"), np.random.default_rng(4), shard_sizes=(3, 3),
                         sweeps=3, scene_length=2)


def _items(fx: Fixture, **overrides: object) -> dict[str, object]:
    config = DataConfig(**{"batch_size": 1, "num_workers": 0, **overrides})  # type: ignore[arg-type]
    return {item.current.token: item for item in ShardStream(fx.root, config, seed=7)}


@pytest.mark.parametrize("augment", [
    AugmentConfig(scale=False),  # flips and rotation: xy distances to the origin are kept exactly
    AugmentConfig(),
])
def test_augmentation_keeps_pairing_and_geometry(fx: Fixture, augment: AugmentConfig) -> None:
    plain = _items(fx, augment=AugmentConfig.off())
    moved = _items(fx, augment=augment)
    for token, item in moved.items():
        ref = plain[token]
        for frame, base in ((item.current, ref.current), (item.prev, ref.prev), (item.next, ref.next)):
            assert not np.allclose(frame.aug_from_lidar, np.eye(4))
            for cloud, cloud0 in ((frame.sparse, base.sparse), (frame.dense, base.dense)):
                assert len(cloud) == len(cloud0)  # no point dropped
                np.testing.assert_array_equal(cloud.superpoint, cloud0.superpoint)  # nor reordered
                np.testing.assert_array_equal(cloud.features, cloud0.features)
                r = np.linalg.norm(cloud.xyz[:, :2], axis=1)
                r0 = np.linalg.norm(cloud0.xyz[:, :2], axis=1)
                scale = abs(np.linalg.det(frame.aug_from_lidar[:3, :3])) ** (1 / 3)
                np.testing.assert_allclose(r, scale * r0, rtol=1e-5, atol=1e-4)
                np.testing.assert_allclose(cloud.xyz[:, 2], scale * cloud0.xyz[:, 2], rtol=1e-5, atol=1e-4)
                # the same transform moves the frame's sparse and dense clouds
                np.testing.assert_allclose(
                    cloud.xyz, transform_points(frame.aug_from_lidar, cloud0.xyz), rtol=1e-5, atol=1e-4
                )
        # t - dt, t and t + dt are augmented independently
        assert not np.allclose(item.prev.aug_from_lidar, item.current.aug_from_lidar)


def test_transform_draws() -> None:
    rng = np.random.default_rng(0)
    draws = [sample_aug_from_lidar(AugmentConfig(), rng) for _ in range(400)]
    scales = [abs(np.linalg.det(t[:3, :3])) ** (1 / 3) for t in draws]
    assert 0.95 <= min(scales) and max(scales) <= 1.05
    flipped = [np.linalg.det(t[:3, :3]) < 0 for t in draws]  # one flip -> mirror; two -> rotation by pi
    assert 0.35 < np.mean(flipped) < 0.65
    assert all(t[2, 2] > 0 and np.allclose(t[:3, 3], 0) for t in draws)  # z up, no translation
    off = sample_aug_from_lidar(AugmentConfig.off(), rng)
    np.testing.assert_array_equal(off, np.eye(4))


@pytest.mark.parametrize("k", [0, 1, 2, None])
def test_max_dense_sweeps_cuts_the_dense_cloud(fx: Fixture, k: int | None) -> None:
    items = _items(fx, augment=AugmentConfig.off(), max_dense_sweeps=k, temporal=False)
    for token, item in items.items():
        lag = fx.samples[token].dense_lag
        keep = lag <= (k or 0) * SWEEP_LAG_S + 1e-6 if k is not None else np.ones_like(lag, dtype=bool)
        dense = item.current.dense
        assert len(dense) == int(keep.sum())
        np.testing.assert_allclose(dense.features[:, 1], lag[keep])
        # the keyframe's own points always stay, first and in order
        np.testing.assert_array_equal(dense.xyz[: len(item.current.sparse)], item.current.sparse.xyz)


def test_sweep_mask_helper() -> None:
    lag = np.array([0, 0, 0.1, 0.1, 0.05, 0.2], np.float32)
    assert dense_sweep_mask(lag, None) is None and dense_sweep_mask(lag, 3) is None
    assert dense_sweep_mask(lag, 0).tolist() == [True, True, False, False, False, False]
    assert dense_sweep_mask(lag, 1).tolist() == [True, True, False, False, True, False]


def test_bad_augment_config() -> None:
    with pytest.raises(ConfigError, match="flip_p"):
        AugmentConfig(flip_p=1.5)
    with pytest.raises(ConfigError, match="scale_range"):
        AugmentConfig(scale_range=(1.1, 0.9))
