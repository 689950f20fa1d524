"""The dataset adapter contract as one reusable check: `check_adapter(adapter)`.

`superflow.pipeline.datasets.adapter.DatasetAdapter` says what the engine needs of a dataset; this
module asserts it on a real adapter over real (tiny) files, member by member, with messages that
name the member, the token and what was wrong. Every adapter's tests call it (docs/ADDING_A_DATASET.md):

    check_adapter(MyAdapter(root))                     # reads only; never modifies the dataset
    check_stamp_follows_file(adapter, token, path)     # touches `path`: call it on a COPY of the dataset

Records are checked for every sample; the array loaders (scan, sweep, image, camera_truth) for the
first `max_samples` samples of each scene, so it stays fast on a large dataset.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.base.records import CameraFrame, CameraTruth, KeyframeRecord, LidarScan, SceneRecord

UNKNOWN_TOKEN = "no-such-sample-token-0000"
RIGID_ATOL = 1e-4  # calibrated rotations are orthonormal to ~1e-6, not exactly (SemanticKITTI's Tr)


def check_adapter(adapter: Any, *, max_samples: int = 3) -> None:
    """Assert the whole `DatasetAdapter` contract on `adapter` (read-only; AssertionError says what broke)."""
    name = adapter.name
    assert isinstance(name, str) and name, f"adapter.name must be a non-empty str, got {name!r}"
    classes = adapter.class_names
    assert isinstance(classes, tuple) and classes, f"{name}: class_names must be a non-empty tuple, got {classes!r}"
    assert all(isinstance(c, str) and c for c in classes), f"{name}: class_names must be non-empty strs: {classes!r}"
    assert isinstance(adapter.has_cameras, bool), f"{name}: has_cameras must be a bool, got {adapter.has_cameras!r}"
    assert isinstance(adapter.has_poses, bool), f"{name}: has_poses must be a bool, got {adapter.has_poses!r}"
    if adapter.has_cameras:
        channels = adapter.camera_channels
        assert isinstance(channels, tuple) and channels and len(set(channels)) == len(channels), \
            f"{name}: camera_channels must be a non-empty tuple of distinct names, got {channels!r}"

    scenes = check_scenes(adapter)
    for scene in scenes:
        records = [check_record(adapter, scene, token) for token in scene.sample_tokens]
        check_scene_order(adapter, scene, records)
        for record in records[:max_samples]:
            check_loaders(adapter, record)
            check_stamp(adapter, record.sample_token)

    dataset_stamp = adapter.dataset_stamp()
    assert _json(dataset_stamp, f"{name}: dataset_stamp()") == _json(adapter.dataset_stamp(), ""), \
        f"{name}: dataset_stamp() differs between two calls"
    try:
        adapter.record(UNKNOWN_TOKEN)
    except DatasetError:
        pass
    except Exception as e:  # noqa: BLE001 - the point is to say which type it was
        raise AssertionError(f"{name}: record(unknown token) must raise a DatasetError subclass "
                             f"(superflow.pipeline.base.errors), raised {type(e).__name__}: {e}") from e
    else:
        raise AssertionError(f"{name}: record({UNKNOWN_TOKEN!r}) returned instead of raising a DatasetError")


def check_scenes(adapter: Any) -> tuple[SceneRecord, ...]:
    """scenes(): a non-empty tuple of SceneRecords sorted by (unique) name; tokens unique across scenes."""
    scenes = adapter.scenes()
    assert isinstance(scenes, tuple) and scenes, f"{adapter.name}: scenes() must be a non-empty tuple, got {scenes!r}"
    assert all(isinstance(s, SceneRecord) for s in scenes), f"{adapter.name}: scenes() must yield SceneRecords"
    names = [s.name for s in scenes]
    assert names == sorted(names), f"{adapter.name}: scenes() must be sorted by name, got {names}"
    assert len(set(names)) == len(names), f"{adapter.name}: scene names repeat: {names}"
    seen: dict[str, str] = {}
    for scene in scenes:
        assert isinstance(scene.sample_tokens, tuple) and scene.sample_tokens, \
            f"{adapter.name}: scene {scene.name} must have a non-empty tuple of sample tokens"
        for token in scene.sample_tokens:
            assert isinstance(token, str) and token, f"{adapter.name}: scene {scene.name} has token {token!r}"
            assert token not in seen, f"{adapter.name}: token {token} is in scenes {seen[token]} and {scene.name}"
            seen[token] = scene.name
    return scenes


def check_record(adapter: Any, scene: SceneRecord, token: str) -> KeyframeRecord:
    """record(token): a KeyframeRecord of this token and scene, with a rigid float64 pose."""
    record = adapter.record(token)
    where = f"{adapter.name}: record({token!r})"
    assert isinstance(record, KeyframeRecord), f"{where} must be a KeyframeRecord, got {type(record).__name__}"
    assert record.sample_token == token, f"{where}.sample_token is {record.sample_token!r}"
    assert record.scene_name == scene.name, f"{where}.scene_name is {record.scene_name!r}, its scene is {scene.name!r}"
    assert isinstance(record.timestamp_us, (int, np.integer)), \
        f"{where}.timestamp_us must be integer microseconds, got {record.timestamp_us!r}"
    assert_rigid(record.global_from_lidar, f"{where}.global_from_lidar")
    assert isinstance(record.lidar_path, Path) and record.lidar_path.is_absolute(), \
        f"{where}.lidar_path must be an absolute Path, got {record.lidar_path!r}"
    if adapter.has_cameras:
        assert record.cameras, f"{where}: has_cameras is True but the record has no cameras"
        assert {c.channel for c in record.cameras} >= set(adapter.camera_channels), \
            f"{where}: cameras {[c.channel for c in record.cameras]} lack some of camera_channels {adapter.camera_channels}"
        for camera in record.cameras:
            check_camera_frame(camera, f"{where} camera {camera.channel}")
    else:
        assert record.cameras == (), f"{where}: has_cameras is False but the record has cameras"
    previous = record.timestamp_us
    for sweep in record.sweeps:
        what = f"{where} sweep {sweep.sample_data_token}"
        assert_rigid(sweep.lidar_from_sweep, f"{what}.lidar_from_sweep")
        assert sweep.time_lag_s >= 0, f"{what}.time_lag_s must be >= 0, got {sweep.time_lag_s}"
        assert sweep.timestamp_us <= previous, f"{what}: sweeps must be nearest first (timestamps decreasing)"
        previous = sweep.timestamp_us
    return record


def check_camera_frame(camera: CameraFrame, where: str) -> None:
    k = np.asarray(camera.intrinsics)
    assert k.shape == (3, 3), f"{where}.intrinsics must be (3, 3), got {k.shape}"
    assert_rigid(camera.cam_from_lidar, f"{where}.cam_from_lidar")
    assert camera.width > 0 and camera.height > 0, f"{where}: size {camera.width}x{camera.height}"


def check_scene_order(adapter: Any, scene: SceneRecord, records: list[KeyframeRecord]) -> None:
    """Timestamps strictly increase in a scene; prev/next name the adjacent samples ("" and 0 at the ends)."""
    for i, r in enumerate(records):
        where = f"{adapter.name}: record({r.sample_token!r}) of scene {scene.name}"
        prev = records[i - 1] if i > 0 else None
        nxt = records[i + 1] if i + 1 < len(records) else None
        if prev is not None:
            assert r.timestamp_us > prev.timestamp_us, \
                f"{where}: timestamp {r.timestamp_us} does not follow {prev.sample_token}'s {prev.timestamp_us}"
        want = (prev.sample_token if prev else "", prev.timestamp_us if prev else 0,
                nxt.sample_token if nxt else "", nxt.timestamp_us if nxt else 0)
        got = (r.prev_sample_token, r.prev_timestamp_us, r.next_sample_token, r.next_timestamp_us)
        assert got == want, f"{where}: (prev, prev_t, next, next_t) = {got}, scene order says {want}"


def check_loaders(adapter: Any, record: KeyframeRecord) -> None:
    """scan, sweep, image and camera_truth of one record: types, shapes, dtypes, label range."""
    where = f"{adapter.name}: scan({record.sample_token!r})"
    scan = adapter.scan(record)
    assert isinstance(scan, LidarScan), f"{where} must be a LidarScan, got {type(scan).__name__}"
    n = scan.xyz.shape[0] if scan.xyz.ndim == 2 else -1
    for field, shape, dtype in (("xyz", (n, 3), np.float32), ("intensity", (n,), np.float32),
                                ("ring", (n,), np.uint8), ("label", (n,), np.uint8)):
        array = getattr(scan, field)
        assert isinstance(array, np.ndarray), f"{where}.{field} must be an ndarray, got {type(array).__name__}"
        assert array.shape == shape and array.dtype == dtype, \
            f"{where}.{field} must be {shape} {np.dtype(dtype)}, got {array.shape} {array.dtype}"
    assert n > 0, f"{where} has no points"
    assert np.isfinite(scan.xyz).all(), f"{where}.xyz holds NaN or inf"
    top = int(scan.label.max(initial=0))
    assert top <= len(adapter.class_names), \
        f"{where}.label reaches {top}, but there are {len(adapter.class_names)} classes (0 = ignore)"
    for sweep in record.sweeps:
        cloud = adapter.sweep(sweep)
        assert isinstance(cloud, np.ndarray) and cloud.ndim == 2 and cloud.shape[1] == 5 and cloud.dtype == np.float32, \
            f"{adapter.name}: sweep({sweep.sample_data_token!r}) must be (N, 5) float32, got " \
            f"{getattr(cloud, 'shape', None)} {getattr(cloud, 'dtype', type(cloud).__name__)}"
    for camera in record.cameras:
        what = f"{adapter.name}: image({record.sample_token!r} {camera.channel})"
        image = adapter.image(camera)
        assert isinstance(image, np.ndarray) and image.shape == (camera.height, camera.width, 3) \
            and image.dtype == np.uint8, f"{what} must be ({camera.height}, {camera.width}, 3) uint8, " \
            f"got {getattr(image, 'shape', None)} {getattr(image, 'dtype', None)}"
        check_camera_truth(adapter, camera, what.replace("image(", "camera_truth("))


def check_camera_truth(adapter: Any, camera: CameraFrame, where: str) -> None:
    """camera_truth, where the adapter has one (a `CameraTruthAdapter`): maps of the image's size."""
    if not hasattr(adapter, "camera_truth"):
        return
    truth = adapter.camera_truth(camera)
    assert isinstance(truth, CameraTruth), f"{where} must be a CameraTruth, got {type(truth).__name__}"
    size = (camera.height, camera.width)
    assert truth.class_map.shape == size and truth.class_map.dtype == np.int16, \
        f"{where}.class_map must be {size} int16, got {truth.class_map.shape} {truth.class_map.dtype}"
    assert truth.instance.shape == size and truth.instance.dtype == np.int32, \
        f"{where}.instance must be {size} int32, got {truth.instance.shape} {truth.instance.dtype}"


def check_stamp(adapter: Any, token: str) -> None:
    """input_stamp(token): JSON-serialisable and the same on two calls."""
    first = _json(adapter.input_stamp(token), f"{adapter.name}: input_stamp({token!r})")
    assert first == _json(adapter.input_stamp(token), ""), \
        f"{adapter.name}: input_stamp({token!r}) differs between two calls (it must be deterministic)"


def record_files(record: KeyframeRecord) -> tuple[Path, ...]:
    """Every data file a record names: its LiDAR file, its labels, its sweeps and its camera images."""
    files = [record.lidar_path, *([record.lidarseg_path] if record.lidarseg_path is not None else [])]
    files += [s.path for s in record.sweeps] + [c.image_path for c in record.cameras]
    return tuple(files)


def check_stamp_follows_file(adapter: Any, token: str, path: Path) -> None:
    """Give `path` a new mtime and assert input_stamp(token) changes. MODIFIES `path`: use a copy."""
    before = _json(adapter.input_stamp(token), f"{adapter.name}: input_stamp({token!r})")
    bump_mtime(path)
    after = _json(adapter.input_stamp(token), f"{adapter.name}: input_stamp({token!r})")
    assert after != before, f"{adapter.name}: input_stamp({token!r}) did not change when {path} was touched"


def bump_mtime(path: Path) -> None:
    """Move `path`'s mtime 10 s forward (size and content unchanged), as a `touch` or a copy would."""
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10_000_000_000))


def assert_rigid(matrix: Any, where: str) -> None:
    """(4, 4) float64 with an orthonormal, right-handed rotation block and last row (0, 0, 0, 1)."""
    m = np.asarray(matrix)
    assert isinstance(matrix, np.ndarray) and m.shape == (4, 4) and m.dtype == np.float64, \
        f"{where} must be a (4, 4) float64 ndarray, got {type(matrix).__name__} {m.shape} {m.dtype}"
    assert np.isfinite(m).all(), f"{where} holds NaN or inf"
    assert np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]), f"{where}: last row must be (0, 0, 0, 1), got {m[3]}"
    r = m[:3, :3]
    assert np.allclose(r.T @ r, np.eye(3), atol=RIGID_ATOL) and np.linalg.det(r) > 0, \
        f"{where}: rotation block is not orthonormal and right-handed:\n{r}"


def _json(value: Any, where: str) -> str:
    try:
        return json.dumps(value)
    except (TypeError, ValueError) as e:
        raise AssertionError(f"{where} must be JSON-serialisable (json.dumps): {e}") from e
