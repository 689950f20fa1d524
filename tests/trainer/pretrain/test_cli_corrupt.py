"""`superflow-train pretrain` on a shard with a damaged chunk stops with one line naming the shard
and the array (it used to train on garbage, or print a 145-line worker traceback)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from superflow.trainer.cli import main
from tests.trainer.pretrain.pretrain_helpers import tiny_args

SHARD1 = "shards/shard-00001.zarr"


def _chunk(root: Path, key: str) -> Path:
    (chunk,) = [p for p in (root / SHARD1 / key / "c").rglob("*") if p.is_file()]
    return chunk


def _flip(root: Path, key: str) -> None:
    chunk = _chunk(root, key)
    data = bytearray(chunk.read_bytes())
    for i in range(4):
        data[len(data) // 3 + i] ^= 0xFF
    chunk.write_bytes(bytes(data))


@pytest.mark.slow
@pytest.mark.parametrize(("damage", "expected"), [
    (lambda root: _flip(root, "features/pooled"), "array features/pooled has a corrupt chunk"),
    (lambda root: _flip(root, "dense/xyz"), "array dense/xyz has a corrupt chunk"),
    (lambda root: _chunk(root, "features/pooled").unlink(), "array features/pooled has 0 of its"),
])
def test_pretrain_stops_with_one_line_naming_shard_and_array(semantic_data: Path, tmp_path: Path, damage,
                                                             expected: str) -> None:
    data = tmp_path / "data"
    shutil.copytree(semantic_data, data)
    damage(data)
    result = CliRunner().invoke(main, ["pretrain", "--data", str(data), "--out", str(tmp_path / "run"),
                                       *tiny_args("data.num_workers=1", "run.max_steps=20")])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"Error: {data / SHARD1}: {expected}"), result.output
