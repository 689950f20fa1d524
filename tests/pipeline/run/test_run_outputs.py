"""What a run finds in its output folder (issue 20.0, 20.2, 20.5): a task is up to date only while its
outputs exist (a deleted or replaced group, a deleted or swapped stage output, is rebuilt by a plain
re-run); two layouts never share one OUT; only groups the project's records say it wrote are removed,
never through a link; a tampered stored output names the command that recomputes it; an --out in the
dataroot is refused (issue 20.8)."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import pytest

from superflow.pipeline.base.errors import DataFileError, StageError
from superflow.pipeline.dag.codec import TREE_MEMBER
from superflow.schemas.errors import ConfigError
from tests.pipeline.run_helpers import (actions, assert_same_output, baseline_output, cli_args, copy_output, frames_rows,
                                        invoke, kept_baseline_output, run_sync)

SHARD0 = "shards/shard-00000.zarr"


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def test_a_deleted_group_is_rebuilt_by_a_plain_rerun(baseline: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    shutil.rmtree(out / SHARD0)
    result = run_sync(tiny_world, out)
    # The unit's intermediates were released once its shard was written: rebuilding it recomputes them.
    assert set(actions(result.summary).values()) == {"run"}
    assert_same_output(out, baseline)
    assert sorted(p.parent.name for p in (out / "work" / "stages").glob("*/*.npz")) == ["write"]
    assert set(actions(run_sync(tiny_world, out).summary).values()) == {"current"}


def test_a_deleted_group_of_a_kept_folder_is_rewritten_from_its_stored_inputs(tmp_path_factory: pytest.TempPathFactory,
                                                                              tiny_world, tmp_path: Path) -> None:
    out = copy_output(kept_baseline_output(tmp_path_factory, tiny_world), tmp_path / "out")
    shutil.rmtree(out / SHARD0)
    result = run_sync(tiny_world, out, keep_intermediates=True)
    assert actions(result.summary)["write"] == "run" and actions(result.summary)["features"] == "current"
    assert_same_output(out, kept_baseline_output(tmp_path_factory, tiny_world))


def test_a_replaced_group_is_written_again(baseline: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    meta = out / SHARD0 / "zarr.json"
    meta.write_text(meta.read_text().replace('"schema_version"', '"schema_version_x"'))  # another group there now
    assert actions(run_sync(tiny_world, out).summary)["write"] == "run"
    assert_same_output(out, baseline)


@pytest.mark.parametrize("damage", ["delete", "swap"])
def test_a_deleted_or_swapped_stage_output_is_recomputed(tmp_path_factory: pytest.TempPathFactory, tiny_world,
                                                         tmp_path: Path, damage: str) -> None:
    baseline = kept_baseline_output(tmp_path_factory, tiny_world)  # stage outputs to damage
    out = copy_output(baseline, tmp_path / "out")
    stored = next((out / "work" / "stages" / "unify").glob("*.npz"))
    if damage == "delete":
        stored.unlink()
    else:  # another stage's output under this name: the sidecar describes another file
        shutil.copyfile(next((out / "work" / "stages" / "project").glob("*.npz")), stored)
    result = run_sync(tiny_world, out, keep_intermediates=True)
    assert actions(result.summary)["unify"] == "run" and actions(result.summary)["project"] == "current"
    assert_same_output(out, baseline)


def test_a_layout_switch_is_refused_and_deletes_nothing(baseline: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    (out / "work" / "layout.json").unlink()  # a folder made before the record: read from its work store
    with pytest.raises(ConfigError, match=r"holds the shards layout .* two layouts never share one output folder.*"
                                          r"output.layout=shards; to write the scans layout, use another --out"):
        run_sync(tiny_world, out, "output.layout=scans")
    assert not (out / "scans").exists()
    assert_same_output(out, baseline)
    scans = tmp_path / "scans"
    assert run_sync(tiny_world, scans, "output.layout=scans").summary.ok
    groups = sorted(p.name for p in (scans / "scans").iterdir())
    with pytest.raises(ConfigError, match=r"holds the scans layout .*superflow-pipeline scans"):
        run_sync(tiny_world, scans, stage="features", force=True)
    assert sorted(p.name for p in (scans / "scans").iterdir()) == groups and not (scans / "shards").exists()
    assert set(actions(run_sync(tiny_world, scans, "output.layout=scans").summary).values()) == {"current"}


def test_a_deleted_scans_group_is_rebuilt(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "scans"
    run_sync(tiny_world, out, "output.layout=scans")
    group = out / frames_rows(out)[0]["shard"]
    shutil.rmtree(group)
    assert actions(run_sync(tiny_world, out, "output.layout=scans").summary)["write"] == "run"
    assert group.is_dir()


def test_only_recorded_groups_are_removed_never_through_a_link(tiny_world, tmp_path: Path,
                                                               caplog: pytest.LogCaptureFixture) -> None:
    out, outside = tmp_path / "out", tmp_path / "outside"
    run_sync(tiny_world, out, "units.max_samples=2")  # three units: shard-00000..00002
    assert sorted(p.name for p in (out / "shards").iterdir()) == [f"shard-0000{i}.zarr" for i in range(3)]
    (out / "shards" / "mine.zarr").mkdir()
    (out / "shards" / "mine.zarr" / "notes.txt").write_text("mine")
    (outside / "precious.zarr").mkdir(parents=True)
    (out / "shards" / "link.zarr").symlink_to(outside / "precious.zarr")
    with caplog.at_level(logging.INFO, logger="superflow.pipeline.run.out_folder"):
        assert run_sync(tiny_world, out).summary.ok  # one unit now: shard-00001 and 00002 are stale
    names = sorted(p.name for p in (out / "shards").iterdir())
    assert names == ["link.zarr", "mine.zarr", "shard-00000.zarr"]
    assert (outside / "precious.zarr").is_dir() and (out / "shards" / "mine.zarr" / "notes.txt").is_file()
    removals = [r for r in caplog.records if r.getMessage().startswith("removing ")]
    assert len(removals) == 2 and all(r.levelno == logging.WARNING for r in removals)
    # What is left alone is said at WARNING too: a user's folder, or a link, inside the output folder.
    left_alone = {Path(r.getMessage().split()[1]).name: r.levelno for r in caplog.records
                  if r.getMessage().startswith("leaving ")}
    assert left_alone == {"link.zarr": logging.WARNING, "mine.zarr": logging.WARNING}, left_alone


def test_a_link_where_a_group_goes_is_refused_with_its_reason(baseline: Path, tiny_world, tmp_path: Path) -> None:
    out, outside = copy_output(baseline, tmp_path / "out"), tmp_path / "outside"
    outside.mkdir()
    shutil.move(out / SHARD0, outside / "shard-00000.zarr")
    (out / SHARD0).symlink_to(outside / "shard-00000.zarr")
    with pytest.raises(StageError, match=rf"{out / SHARD0} is a symbolic link .*\(rm {out / SHARD0}, which leaves what it points to alone\)"):
        run_sync(tiny_world, out)
    assert (outside / "shard-00000.zarr" / "zarr.json").is_file()  # never written or removed through it


def test_a_linked_shards_folder_is_neither_written_nor_cleaned_through(baseline: Path, tiny_world,
                                                                      tmp_path: Path) -> None:
    out, outside = copy_output(baseline, tmp_path / "out"), tmp_path / "outside"
    shutil.move(out / "shards", outside)
    (outside / "victim.zarr").mkdir()
    (out / "shards").symlink_to(outside)
    with pytest.raises(StageError, match=rf"{out / 'shards'} is a symbolic link"):
        run_sync(tiny_world, out)
    assert (outside / "victim.zarr").is_dir() and (outside / "shard-00000.zarr").is_dir()


def _tamper(npz: Path) -> None:
    """Rewrite the stored tree as `write_tree` lays an archive out, naming a type outside the stored list,
    at the same size (so that the sidecar's size check passes and the reader meets the tree)."""
    import io
    import zipfile

    import numpy as np

    with zipfile.ZipFile(npz) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    tree = np.lib.format.read_array(io.BytesIO(members[TREE_MEMBER])).tobytes().decode()
    tampered = tree.replace("superflow.pipeline.base.projection:PixelPairs", "superflow.nope:X")
    tampered += " " * (len(tree) - len(tampered))  # JSON allows trailing blanks: the same length
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.frombuffer(tampered.encode(), dtype=np.uint8))
    members[TREE_MEMBER] = buffer.getvalue()
    size = npz.stat().st_size
    with zipfile.ZipFile(npz, "w", allowZip64=True) as archive:
        for name, data in members.items():
            with archive.open(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), "w", force_zip64=True) as member:
                member.write(data)
    assert npz.stat().st_size == size


def test_a_tampered_stored_output_names_the_command_that_recomputes_it(tmp_path_factory: pytest.TempPathFactory,
                                                                       tiny_world, tmp_path: Path) -> None:
    baseline = kept_baseline_output(tmp_path_factory, tiny_world)  # stage outputs to tamper with
    out = copy_output(baseline, tmp_path / "out")
    npz = next((out / "work" / "stages" / "project").glob("*.npz"))
    _tamper(npz)
    with pytest.raises(DataFileError, match=r"superflow.nope:X.*run the same command with --stage project --force"):
        run_sync(tiny_world, out, stage="unify", force=True)
    assert actions(run_sync(tiny_world, out, stage="project", force=True).summary)["project"] == "run"
    run_sync(tiny_world, out)
    assert_same_output(out, baseline)


def _listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_an_out_in_the_dataroot_is_refused_before_anything_is_written(tiny_world, tmp_path: Path) -> None:
    root = Path(tiny_world.dataroot)
    before = _listing(root)
    link = tmp_path / "link"
    link.symlink_to(root)
    for out, where in ((root, "the dataroot"), (root / "superflow-out", "inside the dataroot"),
                       (link / "out", "inside the dataroot")):
        result = invoke(cli_args(tiny_world, out))
        assert result.exit_code != 0 and "Traceback" not in result.output, result.output
        assert f"Error: --out {out} is {where} {root.resolve()}" in result.output, result.output
        assert f"use an --out outside it, e.g. {root.resolve().parent / (root.name + '-superflow')}" in result.output
    assert _listing(root) == before  # nothing written there, nothing removed
