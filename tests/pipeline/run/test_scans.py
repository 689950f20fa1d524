"""Scans through the one engine: both datasets feed one camera-free artifact whose points equal the
adapters' own, with the engine's resume, quarantine and fingerprints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.datasets.nuscenes.io import read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.labels import CLASS_NAMES_16
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader
from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES
from superflow.pipeline.datasets.semantickitti.reader import SemanticKittiReader
from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.scans import write_scans
from superflow.pipeline.run.settings import PipelineConfig
from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti
from superflow.schemas import FRAMES, open_group, read_table
from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from superflow.schemas.scans import POSES_DATASET, POSES_NONE, SCANS
from tests.pipeline.run.poseless_adapter import POSELESS, WITH_POSELESS


@pytest.fixture(scope="module")
def kitti(tmp_path_factory: pytest.TempPathFactory) -> SyntheticKitti:
    """Sequences 00 (train) and 08 (valid), 3 scans each, coarse so that it is quick."""
    return write_synthetic_kitti(tmp_path_factory.mktemp("kitti"), sequences=("00", "08"), scans_per_sequence=3,
                                 azimuth_steps=90, beams=32)


def _frames(out: Path) -> list[dict]:
    return read_table(out / "frames.parquet", FRAMES).to_pylist()


def _stored(out: Path, row: dict) -> dict[str, np.ndarray]:
    group = open_group(out / row["shard"], SCANS)
    assert group.attrs["sample_tokens"][row["index_in_shard"]] == row["sample_token"]
    lo, hi = group["points/offsets"][row["index_in_shard"]:row["index_in_shard"] + 2]
    out_arrays = {name: group[f"points/{name}"][lo:hi] for name in ("xyz", "intensity", "ring", "label")}
    out_arrays["global_from_lidar"] = group["calib/global_from_lidar"][row["index_in_shard"]]
    out_arrays["timestamp_us"] = group["calib/timestamp_us"][row["index_in_shard"]]
    return out_arrays


def test_semantickitti_scans_equal_the_reader(kitti: SyntheticKitti, tmp_path: Path) -> None:
    out = write_scans("semantickitti", kitti.root, tmp_path / "out", max_scans_per_shard=4).out
    rows = _frames(out)
    reader = SemanticKittiReader(kitti.root)
    scans = [s for seq in ("00", "08") for s in reader.scans(seq)]
    assert [r["sample_token"] for r in rows] == [s.token for s in scans]
    assert [r["shard"] for r in rows] == ["scans/scan-00000.zarr"] * 3 + ["scans/scan-00001.zarr"] * 3
    for row, scan in zip(rows, scans):
        points = reader.read_scan(scan.velodyne_path)
        stored = _stored(out, row)
        np.testing.assert_array_equal(stored["xyz"], points[:, :3])
        np.testing.assert_array_equal(stored["intensity"], points[:, 3])
        np.testing.assert_array_equal(stored["label"], reader.read_labels(scan.label_path, len(points)))
        assert not stored["ring"].any()
        np.testing.assert_array_equal(stored["global_from_lidar"], scan.global_from_lidar)
        np.testing.assert_array_equal(np.reshape(row["global_from_lidar"], (4, 4)), scan.global_from_lidar)
        assert stored["timestamp_us"] == row["timestamp_us"] == scan.timestamp_us
        assert (row["num_points"], row["num_dense_points"], row["num_superpixels"]) == (len(points), 0, 0)
        assert (row["dataset"], row["scene_name"], row["superpixel_backend"], row["teacher"]) == (
            "semantickitti", scan.sequence, "", "")
        assert row["prev_sample_token"] == (scan.prev_token or None)
        assert row["next_sample_token"] == (scan.next_token or None)
    assert open_group(out / rows[0]["shard"], SCANS).attrs["class_names"] == list(CLASS_NAMES)
    assert {open_group(out / r["shard"], SCANS).attrs["poses"] for r in rows} == {POSES_DATASET}
    config = resolve_config(PipelineConfig, out / "config.yaml")
    assert (config.dataset.name, config.dataset.split, config.units.max_scans) == ("semantickitti", "", 4)


def test_split_cap_and_rerun(kitti: SyntheticKitti, tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_scans("semantickitti", kitti.root, out, max_scans_per_shard=1)
    rows = _frames(out)
    assert len({r["shard"] for r in rows}) == 6
    # One scan per group: its neighbours live elsewhere, so the links are cut (FRAMES: same shard only).
    assert all(r["prev_sample_token"] is None and r["next_sample_token"] is None for r in rows)
    write_scans("semantickitti", kitti.root, out, split="valid")
    rows = _frames(out)
    assert [r["sample_token"] for r in rows] == ["08_000000", "08_000001", "08_000002"]
    assert sorted(p.name for p in (out / "scans").iterdir()) == ["scan-00000.zarr"]  # stale groups removed
    with pytest.raises(DatasetError, match="no samples to write"):
        write_scans("semantickitti", kitti.root, tmp_path / "empty", split="test")


def test_nuscenes_scans_equal_the_reader(tiny_world, tmp_path: Path) -> None:
    out = write_scans("nuscenes", tiny_world.dataroot, tmp_path / "out", version=tiny_world.version).out
    reader = NuScenesReader(tiny_world.dataroot, tiny_world.version)
    records = list(reader.keyframes())
    rows = _frames(out)
    assert [r["sample_token"] for r in rows] == [r.sample_token for r in records]
    labelled = 0
    for row, record in zip(rows, records):
        cloud = read_points(record.lidar_path)
        stored = _stored(out, row)
        np.testing.assert_array_equal(stored["xyz"], cloud[:, :3])
        np.testing.assert_array_equal(stored["intensity"], cloud[:, 3])
        np.testing.assert_array_equal(stored["ring"], cloud[:, 4].astype(np.uint8))
        labels = reader.labels16(read_lidarseg(record.lidarseg_path, len(cloud)))
        np.testing.assert_array_equal(stored["label"], labels)
        labelled += int((labels > 0).sum())
        np.testing.assert_array_equal(stored["global_from_lidar"], record.global_from_lidar)
        assert stored["timestamp_us"] == record.timestamp_us
        assert row["prev_sample_token"] == (record.prev_sample_token or None)
        assert row["next_sample_token"] == (record.next_sample_token or None)
        assert row["dataset"] == f"nuscenes/{tiny_world.version}"
    assert labelled > 0
    assert open_group(out / rows[0]["shard"], SCANS).attrs["class_names"] == list(CLASS_NAMES_16[1:])
    assert open_group(out / rows[0]["shard"], SCANS).attrs["poses"] == POSES_DATASET


def test_a_dataset_without_poses_is_written_as_such(kitti: SyntheticKitti, tmp_path: Path) -> None:
    # The adapter's has_poses reaches the groups' attr; its records carry the identity, which is stored as is.
    out = write_scans(POSELESS.name, kitti.root, tmp_path / "out", options=RunOptions(scheduler="sync", progress=False),
                      adapters=WITH_POSELESS).out
    rows = _frames(out)
    assert len(rows) == 6 and {r["dataset"] for r in rows} == {POSELESS.name}
    for row in rows:
        group = open_group(out / row["shard"], SCANS)
        assert group.attrs["poses"] == POSES_NONE
        np.testing.assert_array_equal(group["calib/global_from_lidar"][row["index_in_shard"]], np.eye(4))


def test_bad_requests(kitti: SyntheticKitti, tiny_world, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown dataset 'lyft'; known datasets: nuscenes, semantickitti"):
        write_scans("lyft", kitti.root, tmp_path / "a")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="no versions"):
        write_scans("semantickitti", kitti.root, tmp_path / "a", version="v1.0-mini")
    with pytest.raises(ConfigError, match="unknown SemanticKITTI split"):
        write_scans("semantickitti", kitti.root, tmp_path / "a", split="val")
    with pytest.raises(ConfigError, match="nuScenes splits are scene lists"):
        write_scans("nuscenes", tiny_world.dataroot, tmp_path / "a", version=tiny_world.version, split="train")
    assert not (tmp_path / "a").exists()


def test_commands(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(pipeline_main, ["synth-kitti", "--out", str(tmp_path / "k"), "--sequences", "08", "--scans", "2",
                                                 "--azimuth-steps", "64", "--beams", "32"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(pipeline_main, ["scans", "--dataset", "semantickitti", "--dataroot", str(tmp_path / "k"),
                                           "--split", "valid", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert [r["sample_token"] for r in _frames(tmp_path / "o")] == ["08_000000", "08_000001"]
    result = runner.invoke(pipeline_main, ["scans", "--dataset", "semantickitti", "--dataroot", str(tmp_path / "k"),
                                           "--version", "v1", "--out", str(tmp_path / "o")])
    assert result.exit_code != 0 and "no versions" in result.output


def test_scans_resume_quarantine_and_repair(kitti: SyntheticKitti, tmp_path: Path) -> None:
    """A bad label file quarantines its scan only; the other groups are kept; repairing it re-runs only
    its unit (no --force)."""
    root = tmp_path / "kitti"
    import shutil

    shutil.copytree(kitti.root, root)
    label = root / "sequences" / "08" / "labels" / "000001.label"
    good = label.read_bytes()
    label.write_bytes(good[:-4])  # one point short: a DataFileError naming the file
    out = tmp_path / "out"
    result = write_scans("semantickitti", root, out)
    rows = _frames(out)
    bad = [r for r in rows if r["status"] != "ok"]
    assert [r["sample_token"] for r in bad] == ["08_000001"] and "000001.label" in bad[0]["status"]
    assert not result.summary.ok and len(rows) == 6
    label.write_bytes(good)
    again = write_scans("semantickitti", root, out)
    assert again.summary.ok and all(r["status"] == "ok" for r in _frames(out))
    ran = {s.stage: s.units_run for s in again.summary.stages}
    assert ran == {"points": 1, "write": 1}  # only sequence 08's unit: 00 was up to date


def test_run_command_writes_scans_for_a_camera_free_dataset(kitti: SyntheticKitti, tmp_path: Path) -> None:
    result = CliRunner().invoke(pipeline_main, ["run", "--dataset", "semantickitti", "--dataroot", str(kitti.root), "--out",
                                              str(tmp_path / "o"), "--scheduler", "sync", "--limit", "4",
                                              "--no-progress"])
    assert result.exit_code == 0, result.output
    rows = _frames(tmp_path / "o")
    assert [r["sample_token"] for r in rows] == ["00_000000", "00_000001", "00_000002", "08_000000"]
    assert {r["shard"] for r in rows} == {"scans/scan-00000.zarr", "scans/scan-00001.zarr"}
    refused = CliRunner().invoke(pipeline_main, ["run", "--dataset", "semantickitti", "--dataroot", str(kitti.root), "--out",
                                               str(tmp_path / "p"), "output.layout=shards"])
    assert refused.exit_code != 0 and "has no cameras" in refused.output


def test_validate_checks_a_scans_folder(kitti: SyntheticKitti, tmp_path: Path) -> None:
    from superflow.pipeline.tools.validate import validate_output

    out = write_scans("semantickitti", kitti.root, tmp_path / "out").out
    report = validate_output(out)
    assert report.ok, report.format()
    assert (report.samples_ok, report.shards_checked) == (6, 2)
    chunk = next(p for p in (out / "scans" / "scan-00001.zarr" / "points" / "xyz").rglob("*") if p.is_file()
                 and p.name != "zarr.json")
    data = bytearray(chunk.read_bytes())
    data[len(data) // 3] ^= 0xFF
    chunk.write_bytes(bytes(data))
    report = validate_output(out)
    assert not report.ok and "scan-00001.zarr" in report.format() and "corrupt" in report.format()
