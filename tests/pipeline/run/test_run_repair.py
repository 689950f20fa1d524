"""A repaired input is picked up by a plain re-run (issue 12, item 3): the fingerprints cover the table
rows each unit's records come from and the size and mtime of every file it reads, so the re-run redoes
exactly the units that changed, and the result equals an uninterrupted clean run."""

from __future__ import annotations

from pathlib import Path

import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.schemas import QUARANTINED_PREFIX
from tests.conftest import TinyWorld
from tests.pipeline.run_helpers import (
    assert_same_output,
    baseline_output,
    cli_args,
    frames_rows,
    invoke,
    keyframe_tokens,
    run_sync,
)
from tests.pipeline.world_edits import edit_table, keyframe_rows, row, world_copy


def lidar_file(world: TinyWorld, index: int) -> Path:
    token = keyframe_tokens(world)[index]
    return open_adapter(adapter_entry("nuscenes"), str(world.dataroot), world.version, num_sweeps=2).record(token).lidar_path


def statuses(out: Path) -> list[str]:
    return [r["status"] for r in frames_rows(out)]


def test_a_repaired_file_is_picked_up(tiny_world: TinyWorld, tmp_path: Path,
                                      tmp_path_factory: pytest.TempPathFactory) -> None:
    world = world_copy(tiny_world, tmp_path / "world")
    path = lidar_file(world, 2)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2 + 3])  # not a multiple of 20 bytes: truncated
    out = tmp_path / "out"
    first = invoke(cli_args(world, out))
    assert first.exit_code == 1 and path.name in first.output
    assert "run the same command again" in first.output and "--force is not needed" in first.output
    assert statuses(out)[2].startswith(QUARANTINED_PREFIX + "project: LiDAR file")
    path.write_bytes(good)  # the user re-extracts the file
    second = invoke(cli_args(world, out))
    assert second.exit_code == 0, second.output
    assert_same_output(out, baseline_output(tmp_path_factory, tiny_world))


def test_a_repaired_table_row_is_picked_up(tiny_world: TinyWorld, tmp_path: Path,
                                           tmp_path_factory: pytest.TempPathFactory) -> None:
    world = world_copy(tiny_world, tmp_path / "world")
    pose = keyframe_rows(world, keyframe_tokens(world)[1])["CAM_BACK_LEFT"]["ego_pose_token"]
    table = Path(world.dataroot) / world.version / "ego_pose.json"
    good = table.read_bytes()
    edit_table(world, "ego_pose", lambda rows: row(rows, pose)["rotation"].__setitem__(0, float("nan")))
    out = tmp_path / "out"
    assert invoke(cli_args(world, out)).exit_code == 1
    assert statuses(out)[1].startswith(QUARANTINED_PREFIX) and pose in statuses(out)[1]
    table.write_bytes(good)
    assert invoke(cli_args(world, out)).exit_code == 0
    assert_same_output(out, baseline_output(tmp_path_factory, tiny_world))


def test_only_the_units_that_read_the_changed_file_rerun(tiny_world: TinyWorld, tmp_path: Path) -> None:
    world = world_copy(tiny_world, tmp_path / "world")
    out = tmp_path / "out"
    units = "units.max_samples=2"  # 3 units: keyframes 0-1, 2-3, 4
    assert run_sync(world, out, units).summary.ok
    path = lidar_file(world, 3)
    good = path.read_bytes()
    path.write_bytes(good[:-7])
    broken = run_sync(world, out, units).summary
    assert [q.sample_token for q in broken.quarantined] == [keyframe_tokens(world)[3]]
    stages = [s.stage for s in broken.stages]
    assert {s.stage: s.units_run for s in broken.stages} == dict.fromkeys(stages, 1)
    path.write_bytes(good)
    repaired = run_sync(world, out, units).summary
    assert repaired.ok
    assert {s.stage: s.units_run for s in repaired.stages} == dict.fromkeys(stages, 1)
    assert {s.stage: s.units_current for s in repaired.stages} == dict.fromkeys(stages, 2)
    assert {s.stage: s.units_run for s in run_sync(world, out, units).summary.stages} == dict.fromkeys(stages, 0)
