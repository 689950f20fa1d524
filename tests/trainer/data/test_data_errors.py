"""Every bad input raises a SuperFlow error whose message names the file and what to run next."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from data_fixtures import _shard_arrays, write_fixture
from superflow.schemas import ArtifactNotFoundError, CorruptChunkError, FRAMES, SHARD, SchemaVersionError, write_group
from superflow.schemas.config import config_from_dict
from superflow.schemas.errors import ConfigError
from superflow.trainer.data.config import DataConfig
from superflow.trainer.data.index import load_index
from superflow.trainer.data.loader import build_loader
from superflow.trainer.data.stream import ShardStream
from superflow.trainer.data.summary import describe_data
from superflow.trainer.errors import TrainerError

torch.set_num_threads(1)

SHARD0 = "shards/shard-00000.zarr"


def _fixture(tmp_path: Path, **kwargs: object) -> Path:
    return write_fixture(tmp_path, np.random.default_rng(5), **kwargs).root  # type: ignore[arg-type]


def _drain(root: Path) -> None:
    list(ShardStream(root, DataConfig(batch_size=1, num_workers=0), seed=0))


def test_missing_frames_parquet(tmp_path: Path) -> None:
    with pytest.raises(ArtifactNotFoundError, match=r"frames\.parquet.*superflow-pipeline run"):
        load_index(tmp_path)


def test_missing_shard(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(2, 2))
    shutil.rmtree(root / SHARD0)
    with pytest.raises(ArtifactNotFoundError, match=r"shard-00000\.zarr.*superflow-pipeline run.*--stage write"):
        build_loader(root, DataConfig(num_workers=0, batch_size=1), seed=0)


def test_frames_of_another_schema_version(tmp_path: Path) -> None:
    root = _fixture(tmp_path)
    table = pq.read_table(root / FRAMES.path)
    meta = {**table.schema.metadata, b"superflow.schema_version": b"2"}
    pq.write_table(table.replace_schema_metadata(meta), root / FRAMES.path)
    with pytest.raises(SchemaVersionError, match=r"frames\.parquet.*v2.*superflow-pipeline run --stage write"):
        load_index(root)


def test_shard_of_another_schema_version(tmp_path: Path) -> None:
    root = _fixture(tmp_path)
    meta_path = root / SHARD0 / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"]["schema_version"] = 0
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(SchemaVersionError, match=r"shard-00000\.zarr.*--stage write"):
        _drain(root)
    with pytest.raises(SchemaVersionError):
        describe_data(root)


def test_no_ok_frame(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(), quarantined=3)
    with pytest.raises(TrainerError, match=r"frames\.parquet: no usable sample.*3 frames are quarantined"):
        load_index(root)


def test_empty_shard(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(2,))
    shutil.rmtree(root / SHARD0)
    attrs = {"dataset": "fixture", "sample_tokens": [], "camera_channels": ["c"] * 6, "class_names": ["n"] * 16,
             "num_sweeps": 0, "superpixel_backend": "slic", "teacher": "demo-random-init", "feature_dim": 4,
             "config_fingerprint": "0"}
    write_group(root / SHARD0, SHARD, _shard_arrays([], 4), attrs)
    with pytest.raises(TrainerError, match=r"shard-00000\.zarr: the shard holds no sample"):
        _drain(root)


def test_features_missing(tmp_path: Path) -> None:
    root = _fixture(tmp_path)
    shutil.rmtree(root / SHARD0 / "features")
    with pytest.raises(TrainerError, match=r"no features/ group.*superflow-pipeline run --from-stage superpixels --force"):
        _drain(root)
    with pytest.raises(TrainerError, match="--from-stage superpixels --force"):
        describe_data(root)


def test_features_of_dimension_zero(tmp_path: Path) -> None:
    root = _fixture(tmp_path, feature_dim=0)
    with pytest.raises(TrainerError, match=r"E=0.*superflow-pipeline run --from-stage superpixels --force"):
        _drain(root)
    with pytest.raises(TrainerError, match=r"E=0.*--from-stage superpixels --force"):
        describe_data(root)


def test_frames_and_shard_disagree(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(3,))
    meta_path = root / SHARD0 / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["attributes"]["sample_tokens"] = meta["attributes"]["sample_tokens"][::-1]
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(TrainerError, match=r"frames\.parquet puts sample tok-00-00 at index 0.*--stage write"):
        _drain(root)


def test_mixed_teachers(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(2,))
    table = pq.read_table(root / FRAMES.path)
    teachers = table["teacher"].to_pylist()
    teachers[0] = "dinov2_vitb14"
    table = table.set_column(table.schema.get_field_index("teacher"), "teacher", [teachers])
    pq.write_table(table, root / FRAMES.path)
    with pytest.raises(TrainerError, match="mix several values of teacher"):
        load_index(root)


def test_too_few_samples_for_the_ranks(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(3,))
    with pytest.raises(TrainerError, match="cannot give every one of 2 rank"):
        ShardStream(root, DataConfig(batch_size=2), seed=0, rank=0, world_size=2)


def test_bad_rank_arguments(tmp_path: Path) -> None:
    root = _fixture(tmp_path, shard_sizes=(4,))
    with pytest.raises(ConfigError, match="both rank and world_size"):
        ShardStream(root, DataConfig(batch_size=1), seed=0, rank=1)
    with pytest.raises(ConfigError, match="0 <= rank < world_size"):
        ShardStream(root, DataConfig(batch_size=1), seed=0, rank=2, world_size=2)


def test_bad_data_config() -> None:
    with pytest.raises(ConfigError, match="batch_size"):
        DataConfig(batch_size=0)
    with pytest.raises(ConfigError, match="max_dense_sweeps"):
        DataConfig(max_dense_sweeps=-1)
    with pytest.raises(ConfigError, match="unknown config key 'augment.rotate'"):
        config_from_dict(DataConfig, {"augment": {"rotate": False}})
    assert config_from_dict(DataConfig, {"augment": {"scale": False}}).augment.rotate_z


def _flip_chunk_bytes(root: Path, key: str) -> None:
    (chunk,) = [p for p in (root / SHARD0 / key / "c").rglob("*") if p.is_file()]
    data = bytearray(chunk.read_bytes())
    for i in range(4):
        data[len(data) // 3 + i] ^= 0xFF
    chunk.write_bytes(bytes(data))


@pytest.mark.parametrize("num_workers", [0, 1])
@pytest.mark.parametrize("key", ["features/pooled", "dense/xyz"])
def test_a_corrupt_chunk_stops_with_one_line_naming_shard_and_array(tmp_path: Path, key: str, num_workers: int) -> None:
    root = _fixture(tmp_path)
    _flip_chunk_bytes(root, key)
    loader = build_loader(root, DataConfig(batch_size=1, num_workers=num_workers), seed=0)
    with pytest.raises(CorruptChunkError) as caught:
        list(loader)
    message = str(caught.value)
    assert message.startswith(f"{root / SHARD0}: array {key} has a corrupt chunk"), message
    assert "checksum" in message and "--stage write --force" in message
    assert "Traceback" not in message and "\n" not in message  # not torch's worker traceback


def test_a_deleted_chunk_is_an_error_not_a_constant_loss(tmp_path: Path) -> None:
    root = _fixture(tmp_path)
    (chunk,) = [p for p in (root / SHARD0 / "features/pooled/c").rglob("*") if p.is_file()]
    chunk.unlink()
    with pytest.raises(CorruptChunkError, match=r"shard-00000\.zarr: array features/pooled has 0 of its \d+ chunks"):
        _drain(root)
