"""OUT/work at dataset scale: a run keeps only what later stages and resume need. Every unit's
intermediates are released once its shard is written and verified (feature sums as soon as they are
pooled), unless kept; resume, re-runs, rebuilt shards and --force work on a released folder; clean-work
releases an existing one. (A real SIGKILL partway and its resume: test_run_resume.py, which runs with
the default, releasing.)"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.graph import INTERMEDIATES, STORED_TYPES
from superflow.pipeline.tools.validate import validate_output
from tests.pipeline.run_helpers import (actions, assert_same_output, baseline_output, copy_output, frames_rows, invoke,
                                        kept_baseline_output, run_sync)

STAGES = ("calibrate", "neighbours", "superpixels", "project", "unify", "sweeps", "features", "write")


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


@pytest.fixture(scope="module")
def kept(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return kept_baseline_output(tmp_path_factory, tiny_world)


def stored_files(out: Path) -> list[str]:
    """The stage data files under OUT/work, as 'stage/unit.npz'."""
    return sorted(f"{p.parent.name}/{p.name}" for p in (out / "work" / "stages").glob("*/*.npz"))


def sidecar(out: Path, stage: str) -> dict:
    return json.loads(next((out / "work" / "stages" / stage).glob("*.json")).read_text())


def test_a_run_leaves_no_intermediates_and_the_shards_of_a_kept_run(baseline: Path, kept: Path) -> None:
    assert [f.split("/")[0] for f in stored_files(baseline)] == ["write"]  # its frame rows, for frames.parquet
    assert [f.split("/")[0] for f in stored_files(kept)] == sorted(STAGES)
    assert_same_output(baseline, kept)
    released = {stage: sidecar(baseline, stage)["released"] for stage in STAGES}
    assert released["superpixels"] == ["superpixels", "segment_features"] and released["write"] == []
    assert sorted(n for names in released.values() for n in names) == sorted(INTERMEDIATES)
    assert validate_output(baseline).ok


def test_feature_sums_go_once_pooled_while_sweeps_still_needs_the_superpixels(kept: Path, tiny_world,
                                                                               tmp_path: Path) -> None:
    out = copy_output(kept, tmp_path / "out")
    for stage in ("sweeps", "write"):  # as if the run were at the point where features has pooled the maps
        for path in (out / "work" / "stages" / stage).glob("*"):
            path.unlink()
    run_sync(tiny_world, out, to_stage="features")
    assert sidecar(out, "superpixels")["released"] == ["segment_features"]
    store = ArtifactStore(out / "work", types=STORED_TYPES)
    unit = next((out / "work" / "stages" / "superpixels").glob("*.json")).stem
    assert set(store.read_outputs("superpixels", unit)) == {"superpixels"}  # what sweeps still reads
    result = run_sync(tiny_world, out)
    assert {s for s, a in actions(result.summary).items() if a == "run"} == {"sweeps", "write"}
    assert_same_output(out, kept)
    assert [f.split("/")[0] for f in stored_files(out)] == ["write"]


def test_a_stopped_run_resumes_to_the_same_shards_and_a_rerun_does_nothing(kept: Path, tiny_world,
                                                                           tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_sync(tiny_world, out, to_stage="unify")  # stopped before sweeps, features and write
    assert {f.split("/")[0] for f in stored_files(out)} == {"calibrate", "superpixels", "project", "unify"}
    result = run_sync(tiny_world, out)
    assert {s for s, a in actions(result.summary).items() if a == "run"} == {"neighbours", "sweeps", "features", "write"}
    assert_same_output(out, kept)
    before = {p: p.stat().st_mtime_ns for p in (out / "work" / "stages").rglob("*")}
    assert set(actions(run_sync(tiny_world, out).summary).values()) == {"current"}
    # Nothing rebuilt, rewritten or released again (only the run's records, manifest and groups, are rewritten).
    assert {p: p.stat().st_mtime_ns for p in (out / "work" / "stages").rglob("*")} == before


def test_a_kill_while_releasing_leaves_a_folder_that_resumes_exactly(kept: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(kept, tmp_path / "out")
    store = ArtifactStore(out / "work", types=STORED_TYPES)
    unit = next((out / "work" / "stages" / "superpixels").glob("*.json")).stem
    # Killed after the superpixels file was rewritten without the feature sums, before its sidecar.
    store.write_outputs("superpixels", unit, store.read_outputs("superpixels", unit, ["superpixels"]))
    result = run_sync(tiny_world, out)
    assert actions(result.summary)["superpixels"] == "run" and actions(result.summary)["write"] == "current"
    assert_same_output(out, kept)
    assert [f.split("/")[0] for f in stored_files(out)] == ["write"]


def test_force_of_a_stage_on_a_released_folder_recomputes_its_inputs(baseline: Path, tiny_world,
                                                                     tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    result = run_sync(tiny_world, out, stage="features", force=True)
    assert {s for s, a in actions(result.summary).items() if a == "run"} == {
        "calibrate", "superpixels", "project", "unify", "features"}
    assert [f.split("/")[0] for f in stored_files(out)] == ["features", "write"]  # the stage asked for: kept
    assert_same_output(out, baseline)
    assert set(actions(run_sync(tiny_world, out).summary).values()) == {"current"}
    assert [f.split("/")[0] for f in stored_files(out)] == ["write"]


def test_clean_work_releases_a_kept_folder(kept: Path, baseline: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(kept, tmp_path / "out")
    result = invoke(["clean-work", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"released {len(INTERMEDIATES)} intermediate output(s)" in result.output
    assert stored_files(out) == stored_files(baseline)
    assert set(actions(run_sync(tiny_world, out).summary).values()) == {"current"}
    assert_same_output(out, kept)
    again = invoke(["clean-work", "--out", str(out)])
    assert again.exit_code == 0 and "released 0 intermediate output(s)" in again.output


def test_clean_work_keeps_what_a_missing_shard_needs(kept: Path, tiny_world, tmp_path: Path) -> None:
    out = copy_output(kept, tmp_path / "out")
    shutil.rmtree(out / frames_rows(out)[0]["shard"])
    assert invoke(["clean-work", "--out", str(out)]).exit_code == 0
    # What write reads stays (write's shard is not in place, so it is not done with them); the
    # superpixels go: all of their readers (unify, sweeps, features) are done.
    assert {f.split("/")[0] for f in stored_files(out)} == set(STAGES) - {"superpixels"}
    result = run_sync(tiny_world, out)
    assert actions(result.summary)["write"] == "run" and actions(result.summary)["features"] == "current"
    assert_same_output(out, kept)


def test_clean_work_leaves_outputs_of_an_older_stage_version_for_the_next_run(kept: Path, tiny_world,
                                                                              tmp_path: Path) -> None:
    """A store kept before an upgrade: the superpixels file of an older stage version holds other
    outputs than today's declaration (this one lacks segment_features). clean-work releases the rest
    and leaves that file; the next run recomputes it and gives the same shards. (Only the superpixels
    sidecar and its readers' records of it are made old here, so the readers stay current.)"""
    out = copy_output(kept, tmp_path / "out")
    store = ArtifactStore(out / "work", types=STORED_TYPES)
    unit = next((out / "work" / "stages" / "superpixels").glob("*.json")).stem
    size = store.write_outputs("superpixels", unit, store.read_outputs("superpixels", unit, ["superpixels"])).stat().st_size
    side = out / "work" / "stages" / "superpixels" / f"{unit}.json"
    record = json.loads(side.read_text())
    old = "0" * len(record["fingerprint"])  # an older version's fingerprint, as its readers recorded it
    side.write_text(json.dumps({**record, "version": record["version"] - 1, "fingerprint": old, "data_bytes": size}))
    for reader in (out / "work" / "stages").glob(f"*/{unit}.json"):
        entry = json.loads(reader.read_text())
        entry["inputs"] = {k: old if v == record["fingerprint"] else v for k, v in entry["inputs"].items()}
        reader.write_text(json.dumps(entry))
    result = invoke(["clean-work", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert [f.split("/")[0] for f in stored_files(out)] == ["superpixels", "write"]
    run = run_sync(tiny_world, out)
    assert actions(run.summary)["superpixels"] == "run"
    assert_same_output(out, kept)


def test_clean_work_of_a_folder_without_a_work_store_is_one_line(tmp_path: Path) -> None:
    result = invoke(["clean-work", "--out", str(tmp_path)])
    assert result.exit_code != 0 and "has no work folder" in result.output


def test_the_scans_layout_releases_its_points_and_rebuilds_a_deleted_group(tiny_world, tmp_path: Path) -> None:
    kept, out = tmp_path / "kept", tmp_path / "out"
    assert run_sync(tiny_world, kept, "output.layout=scans", keep_intermediates=True).summary.ok
    assert run_sync(tiny_world, out, "output.layout=scans").summary.ok
    assert stored_files(kept) == sorted(f.replace("write", "points") for f in stored_files(out)) + stored_files(out)
    assert [f.split("/")[0] for f in stored_files(out)] == ["write"]
    assert set(actions(run_sync(tiny_world, out, "output.layout=scans").summary).values()) == {"current"}
    group = out / frames_rows(out)[0]["shard"]
    shutil.rmtree(group)
    result = run_sync(tiny_world, out, "output.layout=scans")
    assert set(actions(result.summary).values()) == {"run"} and group.is_dir()
    assert frames_rows(out) == frames_rows(kept)
    rebuilt, same = zarr.open_group(group, mode="r"), zarr.open_group(kept / frames_rows(kept)[0]["shard"], mode="r")
    arrays = sorted(name for name, _ in same.members(max_depth=None) if isinstance(same[name], zarr.Array))
    assert arrays and all(np.array_equal(rebuilt[name][...], same[name][...]) for name in arrays)
    assert [f.split("/")[0] for f in stored_files(out)] == ["write"]
