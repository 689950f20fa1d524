"""Bad input raises our error types, naming the file or token: corrupt copies of the hand-made world."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.datasets.nuscenes.io import check_image, read_image, read_lidarseg, read_points
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader
from superflow.pipeline.datasets.nuscenes.labels import labels16_lut
from superflow.pipeline.base.errors import (
    CalibrationError,
    DatasetError,
    DataFileError,
    MissingRecordError,
    MissingTableError,
    PathOutsideDatarootError,
)


def test_missing_table_names_the_file_and_the_dataroot(world_copy) -> None:
    (world_copy.dataroot / world_copy.version / "sample_data.json").unlink()
    with pytest.raises(MissingTableError, match=r"sample_data\.json.*dataroot.*version"):
        NuScenesReader(world_copy.dataroot, world_copy.version)


def test_wrong_version_says_so(handmade_world) -> None:
    with pytest.raises(MissingTableError, match="v1.0-trainval"):
        NuScenesReader(handmade_world.dataroot, "v1.0-trainval")


def test_unreadable_table(world_copy) -> None:
    (world_copy.dataroot / world_copy.version / "ego_pose.json").write_text('[{"token": ')
    with pytest.raises(MissingTableError, match="ego_pose.json"):
        NuScenesReader(world_copy.dataroot, world_copy.version)


def test_missing_lidarseg_table_is_not_an_error(world_copy) -> None:
    (world_copy.dataroot / world_copy.version / "lidarseg.json").unlink()
    record = NuScenesReader(world_copy.dataroot, world_copy.version).keyframe("sample0")
    assert record.lidarseg_path is None


@pytest.mark.parametrize("n_bytes", [0, 20 * 7 + 3])
def test_truncated_point_file(world_copy, n_bytes: int) -> None:
    path = world_copy.dataroot / "samples/LIDAR_TOP/key0.pcd.bin"
    path.write_bytes(path.read_bytes()[:n_bytes])
    with pytest.raises(DataFileError, match="key0.pcd.bin"):
        read_points(path)


def test_missing_point_file(world_copy) -> None:
    record = NuScenesReader(world_copy.dataroot, world_copy.version, n_sweeps=1).keyframe("sample0")
    record.sweeps[0].path.unlink()
    with pytest.raises(DataFileError, match="sweep0.pcd.bin"):
        read_points(record.sweeps[0].path)


def test_non_finite_points(world_copy) -> None:
    path = world_copy.dataroot / "samples/LIDAR_TOP/key0.pcd.bin"
    points = read_points(path)
    points[3, 1] = np.nan
    points.tofile(path)
    with pytest.raises(DataFileError, match="NaN"):
        read_points(path)


def test_lidarseg_length_mismatch(handmade_world) -> None:
    path = handmade_world.dataroot / f"lidarseg/{handmade_world.version}/key0_lidarseg.bin"
    assert read_lidarseg(path, 300).shape == (300,)
    with pytest.raises(DataFileError, match=r"key0_lidarseg.bin.*300 labels.*301 points"):
        read_lidarseg(path, 301)


def test_raw_label_not_in_category_table(handmade_world) -> None:
    reader = NuScenesReader(handmade_world.dataroot, handmade_world.version)
    with pytest.raises(DatasetError, match=r"\[40\]"):
        reader.labels16(np.array([1, 40, 2], dtype=np.uint8))


def test_old_category_table_without_index() -> None:
    with pytest.raises(DatasetError, match="nuScenes-lidarseg"):
        labels16_lut([{"name": "vehicle.car"}])


@pytest.mark.parametrize("cut", ["truncate", "garbage"])
def test_corrupt_jpeg(world_copy, cut: str) -> None:
    path = world_copy.dataroot / "samples/CAM_FRONT/cam_front_0.jpg"
    assert check_image(path, width=64, height=48) == (64, 48)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if cut == "truncate" else b"not a jpeg at all")
    with pytest.raises(DataFileError, match="cam_front_0.jpg"):
        check_image(path)


def test_image_of_wrong_size_or_missing(world_copy) -> None:
    path = world_copy.dataroot / "samples/CAM_FRONT/cam_front_0.jpg"
    with pytest.raises(DataFileError, match="64x48"):
        read_image(path, width=1600, height=900)
    path.unlink()
    with pytest.raises(DataFileError, match="cam_front_0.jpg"):
        read_image(path)


@pytest.mark.parametrize("filename", ["../outside.pcd.bin", "samples/../../x.pcd.bin", "/etc/passwd"])
def test_filename_outside_dataroot(world_copy, edit_table, filename: str) -> None:
    edit_table(world_copy, "sample_data", "sweep0", filename=filename)
    reader = NuScenesReader(world_copy.dataroot, world_copy.version, n_sweeps=1)
    reader.keyframe("sample1")  # does not reach sweep0 with one sweep
    with pytest.raises(PathOutsideDatarootError, match="sample_data sweep0"):
        reader.keyframe("sample0")


def test_non_unit_quaternion_names_the_record(world_copy, edit_table) -> None:
    edit_table(world_copy, "calibrated_sensor", "cs_CAM_BACK", rotation=[0.5, 0.5, 0.5, 0.6])
    with pytest.raises(CalibrationError, match="calibrated_sensor cs_CAM_BACK"):
        NuScenesReader(world_copy.dataroot, world_copy.version).keyframe("sample0")
    edit_table(world_copy, "ego_pose", "ego_key1", rotation=[2.0, 0.0, 0.0, 0.0])
    with pytest.raises(CalibrationError, match="ego_pose ego_key1"):
        NuScenesReader(world_copy.dataroot, world_copy.version, camera_channels=["CAM_FRONT"]).keyframe("sample1")


def test_missing_ego_pose_names_the_token(world_copy, edit_table) -> None:
    edit_table(world_copy, "sample_data", "sweep1", ego_pose_token="ego_nowhere")
    reader = NuScenesReader(world_copy.dataroot, world_copy.version, n_sweeps=1)
    with pytest.raises(MissingRecordError, match=r"ego_pose record 'ego_nowhere'.*sample_data sweep1"):
        reader.keyframe("sample1")


def test_broken_sample_links(world_copy, edit_table) -> None:
    edit_table(world_copy, "sample", "sample1", next="sample0")  # a cycle
    with pytest.raises(DatasetError, match="scene-0001"):
        NuScenesReader(world_copy.dataroot, world_copy.version)
