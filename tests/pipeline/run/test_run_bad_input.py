"""A truncated camera JPEG quarantines its sample (recorded with the file's name) and the rest of the
output stays valid; `--strict` stops at it instead."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import NamedTuple

import pyarrow.parquet as pq
import pytest

from superflow.pipeline.tools.inspect import describe_output
from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.tools.validate import validate_output
from superflow.schemas import QUARANTINED_PREFIX
from tests.conftest import TinyWorld
from tests.pipeline.run_helpers import cli_args, frames_rows, invoke, keyframe_tokens


class BadWorld(NamedTuple):
    world: TinyWorld
    token: str  # the keyframe whose CAM_BACK image is truncated
    jpeg: Path


@pytest.fixture(scope="module")
def bad_world(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> BadWorld:
    root = tmp_path_factory.mktemp("bad_world") / "world"
    shutil.copytree(tiny_world.dataroot, root)
    world = TinyWorld(dataroot=root, version=tiny_world.version)
    token = keyframe_tokens(world)[2]
    record = open_adapter(adapter_entry("nuscenes"), str(root), world.version, num_sweeps=2).record(token)
    jpeg = next(c.image_path for c in record.cameras if c.channel == "CAM_BACK")
    data = jpeg.read_bytes()
    jpeg.write_bytes(data[: len(data) // 2])
    return BadWorld(world, token, jpeg)


@pytest.fixture(scope="module")
def bad_run(tmp_path_factory: pytest.TempPathFactory, bad_world: BadWorld) -> tuple[Path, int, str]:
    out = tmp_path_factory.mktemp("bad_out") / "out"
    result = invoke(cli_args(bad_world.world, out))
    return out, result.exit_code, result.output


def test_run_exits_nonzero_and_names_the_file(bad_run: tuple[Path, int, str], bad_world: BadWorld) -> None:
    _, exit_code, output = bad_run
    assert exit_code == 1
    assert "1 quarantined sample(s)" in output and bad_world.jpeg.name in output


def test_frames_quarantine_that_sample_only(bad_run: tuple[Path, int, str], bad_world: BadWorld) -> None:
    out, _, _ = bad_run
    rows = {r["sample_token"]: r for r in frames_rows(out)}
    assert list(rows) == keyframe_tokens(bad_world.world)
    bad = rows.pop(bad_world.token)
    assert bad["status"].startswith(QUARANTINED_PREFIX + "superpixels: JPEG ")
    assert str(bad_world.jpeg) in bad["status"] and "truncated" in bad["status"]
    assert (bad["shard"], bad["index_in_shard"]) == ("", -1)
    assert {r["status"] for r in rows.values()} == {"ok"}
    assert [r["index_in_shard"] for r in rows.values()] == [0, 1, 2, 3]
    # The neighbours skip nothing silently: the frames next to the bad one lose that side.
    tokens = keyframe_tokens(bad_world.world)
    assert rows[tokens[1]]["next_sample_token"] is None and rows[tokens[3]]["prev_sample_token"] is None


def test_manifest_records_the_reason(bad_run: tuple[Path, int, str], bad_world: BadWorld) -> None:
    out, _, _ = bad_run
    records = [r for r in pq.read_table(out / "manifest.parquet").to_pylist() if r["sample_token"] == bad_world.token]
    first = next(r for r in records if r["stage"] == "superpixels")
    assert first["status"] == "quarantined" and str(bad_world.jpeg) in first["reason"]
    write = next(r for r in records if r["stage"] == "write")
    assert write["status"] == "quarantined" and write["shard"] is None
    others = [r for r in pq.read_table(out / "manifest.parquet").to_pylist() if r["sample_token"] != bad_world.token]
    assert {r["status"] for r in others} == {"ok"}


def test_the_rest_validates_and_inspect_reports_it(bad_run: tuple[Path, int, str], bad_world: BadWorld) -> None:
    out, _, _ = bad_run
    report = validate_output(out)
    assert report.ok, report.format()
    assert (report.samples_ok, report.samples_quarantined) == (4, 1)
    text = describe_output(out, sample=bad_world.token)
    assert "samples: 4 ok, 1 quarantined (of 5)" in text
    assert f"quarantined {bad_world.token}: superpixels: JPEG" in text
    assert "no shard data for a quarantined sample" in text


def test_strict_stops_at_the_bad_sample(bad_world: BadWorld, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = invoke(cli_args(bad_world.world, out, "--strict"))
    assert result.exit_code != 0
    assert "strict run stopped" in result.output
    assert bad_world.token in result.output and str(bad_world.jpeg) in result.output
    assert not (out / "frames.parquet").exists()
