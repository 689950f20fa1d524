"""validate reads every chunk (flipped bytes and deleted chunks are problems), checks config.yaml
against the shards' fingerprints, and tells a folder that is not an output from a broken one."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from superflow.pipeline.tools.inspect import describe_output
from superflow.pipeline.tools.validate import validate_output
from superflow.schemas import ArtifactNotFoundError
from tests.pipeline.run_helpers import baseline_output, copy_output, invoke

SHARD0 = "shards/shard-00000.zarr"


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def _chunk_file(out: Path, key: str) -> Path:
    (chunk,) = [p for p in (out / SHARD0 / key / "c").rglob("*") if p.is_file()]
    return chunk


@pytest.mark.parametrize("key", ["features/pooled", "dense/xyz"])
def test_four_flipped_bytes_in_a_chunk_fail_validation(baseline: Path, tmp_path: Path, key: str) -> None:
    out = copy_output(baseline, tmp_path / "out")
    chunk = _chunk_file(out, key)
    data = bytearray(chunk.read_bytes())
    for i in range(4):
        data[len(data) // 2 + i] ^= 0x5A
    chunk.write_bytes(bytes(data))
    report = validate_output(out)
    assert not report.ok
    assert [p for p in report.problems if f"shard-00000.zarr: array {key} has a corrupt chunk" in p], report.format()
    result = invoke(["validate", str(out)])
    assert result.exit_code == 1 and f"array {key} has a corrupt chunk" in result.output


def test_a_deleted_chunk_fails_validation(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    _chunk_file(out, "features/pooled").unlink()
    report = validate_output(out)
    assert [p for p in report.problems if "array features/pooled has 0 of its" in p], report.format()


def test_config_yaml_of_another_run_fails_validation_naming_the_stage(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    assert validate_output(out).ok
    config = yaml.safe_load((out / "config.yaml").read_text())
    config["calibrate"]["dt_s"] = 1.0  # what another run on this folder would have written
    (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    report = validate_output(out)
    (problem,) = [p for p in report.problems if "does not match the fingerprints" in p]
    assert "stage 'neighbours'" in problem and "calibrate.dt_s" in problem and "write" in problem


def test_a_missing_dataset_skips_the_config_check_with_a_note(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    config = yaml.safe_load((out / "config.yaml").read_text())
    config["dataset"]["dataroot"] = str(tmp_path / "gone")
    (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    report = validate_output(out)
    assert report.ok, report.format()
    assert [n for n in report.notes if "config.yaml not checked" in n]


@pytest.mark.parametrize("command", ["validate", "inspect"])
def test_a_folder_that_is_not_an_output_says_so(baseline: Path, command: str) -> None:
    shards = baseline / "shards"
    reader = validate_output if command == "validate" else describe_output
    with pytest.raises(ArtifactNotFoundError, match=rf"{shards} is not a pipeline output folder \({baseline} is one"):
        reader(shards)
    result = invoke([command, str(shards)])
    assert result.exit_code != 0
    assert "is not a pipeline output folder" in result.output and "--stage write" not in result.output


def test_inspect_meeting_a_corrupt_chunk_says_which_in_one_line(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    chunk = _chunk_file(out, "superpixels/point_count")
    data = bytearray(chunk.read_bytes())
    data[len(data) // 3] ^= 0xFF
    chunk.write_bytes(bytes(data))
    result = invoke(["inspect", str(out)])
    assert result.exit_code != 0
    assert f"Error: {out / SHARD0}: array superpixels/point_count has a corrupt chunk" in result.output
    assert "Traceback" not in result.output
