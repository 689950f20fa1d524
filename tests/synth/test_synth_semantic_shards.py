"""`write_semantic_output`: shards packed per sample (pack_group) and frame rows (FrameRow) that agree."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import pytest

from superflow.schemas import FRAMES, SHARD, FrameRow, open_group, pack_group, read_table, split_group, verify_group
from superflow.synth.semantic_shards import write_semantic_output


@pytest.fixture(scope="module")
def semantic_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 scenes x 6 keyframes, 120 points each, 2 sweeps, 6 semantic classes, E = 16."""
    return write_semantic_output(tmp_path_factory.mktemp("semantic_data"), seed=0, shards=2, samples_per_shard=6,
                                 points_per_sample=120, sweeps=2, num_classes=6, feature_dim=16)


def _shards(root: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for path in sorted((root / "shards").glob("*.zarr")):
        out[f"shards/{path.name}"] = verify_group(open_group(path, SHARD), SHARD, str(path))
    return out


def test_shards_hold_the_declared_counts(semantic_data: Path) -> None:
    # The fixture: 2 shards x 6 samples, 120 points, 2 sweeps, 6 classes (one superpixel per class).
    shards = _shards(semantic_data)
    assert len(shards) == 2
    for arrays in shards.values():
        np.testing.assert_array_equal(arrays["points/offsets"], 120 * np.arange(7))
        np.testing.assert_array_equal(arrays["dense/offsets"], 360 * np.arange(7))
        np.testing.assert_array_equal(arrays["superpixels/offsets"], 6 * np.arange(7))
        np.testing.assert_array_equal(arrays["features/offsets"], arrays["superpixels/offsets"])
        np.testing.assert_array_equal(arrays["calib/timestamp_us"] - arrays["calib/timestamp_us"][0], 500_000 * np.arange(6))
        np.testing.assert_array_equal(arrays["calib/global_from_lidar"][:, 0, 3], 2.5 * np.arange(6))


def test_packing_the_written_samples_gives_the_shard_back(semantic_data: Path) -> None:
    for arrays in _shards(semantic_data).values():
        packed = pack_group(SHARD, split_group(SHARD, arrays))
        for key, arr in arrays.items():
            assert packed[key].dtype == arr.dtype and packed[key].shape == arr.shape, key
            np.testing.assert_array_equal(packed[key], arr)


def test_frame_rows_agree_with_the_shards(semantic_data: Path) -> None:
    shards = _shards(semantic_data)
    rows = [FrameRow(**r) for r in read_table(semantic_data / FRAMES.path, FRAMES).to_pylist()]
    assert len(rows) == 12
    for row in rows:
        arrays, i = shards[row.shard], row.index_in_shard
        assert row.num_points == np.diff(arrays["points/offsets"])[i]
        assert row.num_dense_points == np.diff(arrays["dense/offsets"])[i]
        assert row.num_superpixels == np.diff(arrays["superpixels/offsets"])[i]
        assert row.timestamp_us == arrays["calib/timestamp_us"][i]
        np.testing.assert_array_equal(np.reshape(row.global_from_lidar, (4, 4)), arrays["calib/global_from_lidar"][i])
    first, second = rows[0], rows[1]
    assert (first.prev_sample_token, first.next_sample_token) == (None, second.sample_token)
    assert rows[5].next_sample_token is None and rows[6].prev_sample_token is None  # one scene per shard
