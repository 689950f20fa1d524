"""The nuScenes reader on the hand-made world: what each record holds, with known answers."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.datasets.nuscenes.io import check_image, read_image, read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.labels import CLASS_NAMES_16, labels16_lut
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader, multisweep_points
from superflow.pipeline.datasets.nuscenes.labels import LABEL16_OF_CATEGORY
from superflow.pipeline.base.errors import MissingRecordError
from superflow.pipeline.base.geometry import invert_transform, project_to_image, transform_points

TSV = Path("/work/shared/data/nuscenes_lidarseg_32_to_16.tsv")


@pytest.fixture(scope="module")
def reader(handmade_world) -> NuScenesReader:
    return NuScenesReader(handmade_world.dataroot, handmade_world.version, n_sweeps=3)


def test_scenes_and_keyframe_order(reader: NuScenesReader) -> None:
    (scene,) = reader.scenes()
    assert (scene.name, scene.token, scene.sample_tokens) == ("scene-0001", "scene0", ("sample0", "sample1"))
    records = list(reader.keyframes())
    assert [r.sample_token for r in records] == ["sample0", "sample1"]
    assert [r.sample_token for r in reader.keyframes(["scene-0001"])] == ["sample0", "sample1"]
    with pytest.raises(MissingRecordError, match="scene-9999"):
        list(reader.keyframes(["scene-9999"]))


def test_keyframe_links_paths_and_times(reader: NuScenesReader, handmade_world) -> None:
    first, second = reader.keyframe("sample0"), reader.keyframe("sample1")
    assert first.dataset == "nuscenes" and first.scene_name == "scene-0001" and first.lidar_token == "key0"
    assert first.lidar_path == handmade_world.dataroot.absolute() / "samples/LIDAR_TOP/key0.pcd.bin"
    assert first.lidarseg_path.name == "key0_lidarseg.bin"
    assert (first.prev_sample_token, first.next_sample_token) == ("", "sample1")
    assert (second.prev_sample_token, second.next_sample_token) == ("sample0", "")
    assert first.prev_timestamp_us == 0 and first.next_timestamp_us == second.timestamp_us
    assert second.timestamp_us - first.timestamp_us == 500_000
    assert [c.channel for c in first.cameras] == ["CAM_FRONT", "CAM_BACK"]
    cam = first.cameras[0]
    assert (cam.width, cam.height, cam.timestamp_us - first.timestamp_us) == (64, 48, 12_000)
    np.testing.assert_array_equal(cam.intrinsics, [[40, 0, 32], [0, 40, 24], [0, 0, 1]])
    assert read_image(cam.image_path, width=cam.width, height=cam.height).shape == (48, 64, 3)
    with pytest.raises(MissingRecordError, match="nope"):
        reader.keyframe("nope")


def test_sweeps_follow_prev_links_nearest_first(reader: NuScenesReader) -> None:
    first, second = reader.keyframe("sample0"), reader.keyframe("sample1")
    assert [s.sample_data_token for s in first.sweeps] == ["sweep0"]  # the scene starts there
    assert [s.sample_data_token for s in second.sweeps] == ["sweep1", "key0", "sweep0"]
    assert [s.time_lag_s for s in second.sweeps] == pytest.approx([0.25, 0.5, 0.75], abs=1e-12)
    # The sweep transform through key0 must equal the keyframe's own global_from_lidar chain.
    through_key0 = second.sweeps[1].lidar_from_sweep
    np.testing.assert_allclose(through_key0, invert_transform(second.global_from_lidar) @ first.global_from_lidar,
                               atol=1e-12)
    assert len(NuScenesReader(reader.dataroot, reader.version, n_sweeps=1).keyframe("sample1").sweeps) == 1
    assert NuScenesReader(reader.dataroot, reader.version).keyframe("sample1").sweeps == ()


def test_known_point_lands_on_principal_point(reader: NuScenesReader, handmade_world) -> None:
    record = reader.keyframe("sample0")
    cam = record.cameras[0]
    points = read_points(record.lidar_path)
    uv, depth, mask = project_to_image(cam.cam_from_lidar, cam.intrinsics, points[:1, :3], cam.width, cam.height)
    # The point was stored as float32, which moves it by up to ~2e-6 m at ~10 m: ~1e-5 px here.
    np.testing.assert_allclose(uv[0], handmade_world.known_pixel, atol=1e-4)
    assert depth[0] == pytest.approx(10.0, abs=1e-5) and mask[0]


def test_multisweep_stacks_keyframe_then_sweeps(reader: NuScenesReader) -> None:
    record = reader.keyframe("sample1")
    points, lag = multisweep_points(record)
    clouds = [read_points(record.lidar_path)] + [read_points(s.path) for s in record.sweeps]
    assert points.shape == (sum(len(c) for c in clouds), 3) and points.dtype == np.float64
    np.testing.assert_array_equal(points[:300], clouds[0][:, :3].astype(np.float64))
    sweep1 = transform_points(record.sweeps[0].lidar_from_sweep, clouds[1][:, :3])
    np.testing.assert_allclose(points[300:600], sweep1, atol=1e-12)
    np.testing.assert_allclose(np.unique(lag), [0.0, 0.25, 0.5, 0.75], atol=1e-6)
    # The fixture puts 5 ego returns inside |x|, |y| < 0.8 m of every cloud.
    kept, _ = multisweep_points(record, min_distance=1.0)
    assert len(kept) <= len(points) - 4 * 5


def test_lidarseg_and_labels16(reader: NuScenesReader) -> None:
    record = reader.keyframe("sample0")
    raw = read_lidarseg(record.lidarseg_path, len(read_points(record.lidar_path)))
    assert raw.dtype == np.uint8 and raw.shape == (300,)
    labels = reader.labels16(raw)
    expected = np.array([LABEL16_OF_CATEGORY[name] for name in _category_names(reader)])[raw]
    np.testing.assert_array_equal(labels, expected)
    assert reader.class_names == CLASS_NAMES_16 and len(CLASS_NAMES_16) == 17


def _category_names(reader: NuScenesReader) -> list[str]:
    rows = json.loads((reader.dataroot / reader.version / "category.json").read_text())
    return [r["name"] for r in sorted(rows, key=lambda r: r["index"])]


def test_labels16_table_matches_the_shared_tsv() -> None:
    if not TSV.is_file():
        pytest.skip(f"{TSV} is not on this machine")
    with TSV.open() as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    assert len(rows) == 32 == len(LABEL16_OF_CATEGORY)
    for row in rows:
        assert LABEL16_OF_CATEGORY[row["raw_name"]] == int(row["slidr_devkit_idx(0=ignore)"]), row
        assert CLASS_NAMES_16[int(row["slidr_devkit_idx(0=ignore)"])] == row["coarse_name"], row


def test_labels16_maps_by_name_not_by_index() -> None:
    # A release that numbers categories differently still maps each name to its class.
    cats = [{"name": "vehicle.car", "index": 0}, {"name": "noise", "index": 17},
            {"name": "static.vegetation", "index": 3}]
    lut = labels16_lut(cats)
    assert (lut[0], lut[17], lut[3]) == (4, 0, 16)


def test_tiny_world_records_are_consistent(tiny_world) -> None:
    reader = NuScenesReader(tiny_world.dataroot, tiny_world.version, n_sweeps=2)
    records = list(reader.keyframes())
    assert len(records) == sum(len(s.sample_tokens) for s in reader.scenes()) > 1
    for prev, cur in zip(records, records[1:]):
        if prev.scene_token == cur.scene_token:
            assert (prev.next_sample_token, cur.prev_sample_token) == (cur.sample_token, prev.sample_token)
            assert prev.next_timestamp_us == cur.timestamp_us > prev.timestamp_us
    for record in records:
        assert record.lidarseg_path is not None and record.lidar_path.is_file()
        assert [s.time_lag_s for s in record.sweeps] == sorted(s.time_lag_s for s in record.sweeps)
        for cam in record.cameras:
            assert check_image(cam.image_path, width=cam.width, height=cam.height) == (cam.width, cam.height)
            np.testing.assert_allclose(cam.cam_from_lidar[:3, :3] @ cam.cam_from_lidar[:3, :3].T, np.eye(3), atol=1e-12)
