"""The Waymo adapter on the synthetic download: the contract, labels, sweeps, cameras (a known 3D point on
its known pixel in each camera), the two folder layouts, and how far the global-shutter model is from
the rolling-shutter `lidar_camera_projection`."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.geometry import invert_transform, project_to_image
from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.datasets.waymo import columns as col
from superflow.pipeline.datasets.waymo.adapter import CAMERA_CHANNELS, WaymoAdapter
from superflow.pipeline.datasets.waymo.options import WaymoOptions
from superflow.schemas.errors import ConfigError
from superflow.synth.waymo import LABEL_EVERY, SyntheticWaymo
from superflow.synth.waymo_rig import OPTICAL_FROM_CAMERA, undistort
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file, record_files

from .conftest import FRAMES


def test_contract(synthetic_waymo: SyntheticWaymo) -> None:
    adapter = WaymoAdapter(synthetic_waymo.root, num_sweeps=2)
    check_adapter(adapter)
    assert adapter.name == "waymo" and adapter.has_cameras and adapter.has_poses
    assert adapter.camera_channels == CAMERA_CHANNELS == ("FRONT", "FRONT_LEFT", "FRONT_RIGHT", "SIDE_LEFT", "SIDE_RIGHT")
    assert len(adapter.class_names) == 22 and adapter.class_names[0] == "car" and adapter.class_names[-1] == "sidewalk"
    names = [s.name for s in adapter.scenes()]
    assert names == sorted(n for segs in synthetic_waymo.segments.values() for n in segs)


def test_stamp_follows_every_file(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(synthetic_waymo.root, root)
    adapter = WaymoAdapter(root, num_sweeps=1)
    token = adapter.scenes()[0].sample_tokens[1]
    for path in set(record_files(adapter.record(token))):
        check_stamp_follows_file(adapter, token, path)


def test_labelled_frames_and_labels(synthetic_waymo: SyntheticWaymo) -> None:
    adapter = WaymoAdapter(synthetic_waymo.root, options=WaymoOptions(returns=(1, 2)))
    scene = adapter.scenes()[0]
    labelled = [t for t in scene.sample_tokens if adapter.has_labels(t)]
    assert labelled == list(scene.sample_tokens[::LABEL_EVERY]) and len(scene.sample_tokens) == FRAMES
    for token in scene.sample_tokens[:2]:
        record = adapter.record(token)
        scan = adapter.scan(record)
        if token in labelled:
            assert record.lidarseg_path == synthetic_waymo.root / "training" / "lidar_segmentation" / f"{scene.name}.parquet"
            expected = np.concatenate([synthetic_waymo.labels[token][1], synthetic_waymo.labels[token][2]])
            np.testing.assert_array_equal(scan.label, expected)  # waymo.yaml: type k is class k, 0 ignore
            assert len(np.unique(scan.label)) > 5
        else:
            assert record.lidarseg_path is None and not scan.label.any()


def test_sweeps_are_previous_frames_brought_over_by_the_vehicle_poses(synthetic_waymo: SyntheticWaymo) -> None:
    adapter = WaymoAdapter(synthetic_waymo.root, num_sweeps=2, options=WaymoOptions(returns=(1,)))
    tokens = adapter.scenes()[0].sample_tokens
    record = adapter.record(tokens[3])
    assert [s.sample_data_token for s in record.sweeps] == [tokens[2], tokens[1]]
    assert [round(s.time_lag_s, 6) for s in record.sweeps] == [0.1, 0.2]
    poses = synthetic_waymo.frame_poses
    for sweep in record.sweeps:
        expected = invert_transform(poses[tokens[3]]) @ poses[sweep.sample_data_token]
        np.testing.assert_allclose(sweep.lidar_from_sweep, expected, atol=1e-6)
        cloud = adapter.sweep(sweep)
        np.testing.assert_array_equal(cloud[:, :3], adapter.points(sweep.sample_data_token).xyz)
    assert adapter.record(tokens[0]).sweeps == ()


def _pixel_point(synthetic: SyntheticWaymo, token: str, camera: int, u: float, v: float, depth: float) -> np.ndarray:
    """The frame-vehicle point that camera `camera` sees at pixel (u, v), `depth` metres ahead (the rig's
    inverse lens, the camera's pose at mid-readout: the global-shutter model, computed apart from the adapter)."""
    rig = synthetic.cameras[camera - 1]
    k = rig.intrinsics
    x, y = undistort(np.array((u - k[0, 2]) / k[0, 0]), np.array((v - k[1, 2]) / k[1, 1]), rig.distortion)
    optical = np.array([float(x) * depth, float(y) * depth, depth, 1.0])
    world = synthetic.camera_poses[token][camera] @ rig.vehicle_from_camera @ invert_transform(OPTICAL_FROM_CAMERA) @ optical
    return (invert_transform(synthetic.frame_poses[token]) @ world)[:3]


def test_a_known_point_lands_on_its_pixel_in_each_camera(synthetic_waymo: SyntheticWaymo) -> None:
    adapter = WaymoAdapter(synthetic_waymo.root)
    token = adapter.scenes()[1].sample_tokens[4]
    record = adapter.record(token)
    assert [c.channel for c in record.cameras] == list(CAMERA_CHANNELS)
    for number, camera in enumerate(record.cameras, start=1):
        assert camera.distortion is not None and np.any(camera.distortion != 0)
        for u, v, depth in ((0.31 * camera.width, 0.62 * camera.height, 12.0), (3.5, camera.height - 4.25, 30.0)):
            point = _pixel_point(synthetic_waymo, token, number, u, v, depth)
            uv, d, keep = project_to_image(camera.cam_from_lidar, camera.intrinsics, point[None], camera.width,
                                           camera.height, distortion=camera.distortion)
            assert keep[0], (camera.channel, u, v)
            np.testing.assert_allclose(uv[0], (u, v), atol=1e-6)
            np.testing.assert_allclose(d[0], depth, atol=1e-6)


def test_global_shutter_stays_close_to_the_rolling_shutter_projection(synthetic_waymo: SyntheticWaymo) -> None:
    """The adapter's model and the shipped lidar_camera_projection agree within the readout's motion: at
    most a few pixels at these image sizes, a fraction of one in the median (docs/datasets/waymo.md)."""
    adapter = WaymoAdapter(synthetic_waymo.root, options=WaymoOptions(returns=(1,)))
    token = adapter.scenes()[0].sample_tokens[2]
    record, cloud = adapter.record(token), adapter.points(token)
    segment, timestamp, _ = adapter._where(token)
    shipped = adapter.reader(segment).range_images(col.LIDAR_CAMERA_PROJECTION, timestamp, col.TOP, (1,), np.float32)[1]
    theirs = shipped[cloud.ring, cloud.column]
    errors = []
    for number, camera in enumerate(record.cameras, start=1):
        uv, _, keep = project_to_image(camera.cam_from_lidar, camera.intrinsics, cloud.xyz, camera.width, camera.height,
                                       distortion=camera.distortion)
        for slot in (0, 1):
            both = keep & (theirs[:, 3 * slot] == number)
            errors.append(np.hypot(*(uv[both] - theirs[both, 3 * slot + 1:3 * slot + 3]).T))
    error = np.concatenate(errors)
    assert error.size > 1000 and np.median(error) < 1.0 and error.max() < 8.0


def test_split_layouts_and_selection(synthetic_waymo: SyntheticWaymo, tmp_path: Path) -> None:
    root = synthetic_waymo.root
    validation = WaymoAdapter(root, split="validation")
    assert validation.name == "waymo/validation"
    assert [s.name for s in validation.scenes()] == list(synthetic_waymo.segments["validation"])
    one_split = WaymoAdapter(root / "training")  # the component folders themselves
    assert [s.name for s in one_split.scenes()] == list(synthetic_waymo.segments["training"])
    with pytest.raises(ConfigError, match="is one split already"):
        WaymoAdapter(root / "training", split="validation")
    with pytest.raises(ConfigError, match="'val' is not a Waymo split; use one of training, validation, testing"):
        WaymoAdapter(root, split="val")
    with pytest.raises(ConfigError, match="has no testing/ folder"):
        WaymoAdapter(root, split="testing")
    with pytest.raises(ConfigError, match="dataset.scenes names segments \\['nope'\\]"):
        WaymoAdapter(root, scenes=("nope",))
    picked = WaymoAdapter(root, scenes=(synthetic_waymo.segments["training"][1],))
    assert [s.name for s in picked.scenes()] == [synthetic_waymo.segments["training"][1]]


def test_through_the_catalog(synthetic_waymo: SyntheticWaymo) -> None:
    adapter = open_adapter(adapter_entry("waymo"), str(synthetic_waymo.root), "v1.0-trainval", num_sweeps=1,
                           split="training", waymo=WaymoOptions(returns=(1,)))
    assert isinstance(adapter, WaymoAdapter) and adapter.options.returns == (1,) and adapter.num_sweeps == 1
