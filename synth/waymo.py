"""A tiny synthetic Waymo Open Dataset v2 download, in the exact Parquet layout, with known answers.

`write_synthetic_waymo(out)` writes `out/{training,validation}/{tag}/{segment}.parquet` for the eight
components the adapter reads (lidar, lidar_pose, lidar_calibration, vehicle_pose, lidar_segmentation,
camera_image, camera_calibration, lidar_camera_projection), one file per component per segment, with
the column names and Arrow types of the v2 dataclasses (`waymo_tables.py`), rows shuffled and split into
small row groups as the bucket's files are unsorted. Segment i is scene i of the synthetic world, driven
at 10 Hz; every fifth frame (0, 5, ...) is labelled, as Waymo labels about one frame in five.

Everything is smaller than the real sensors (TOP 20 x 240 instead of 64 x 2650 pixels, the short-range
LiDARs 6 x 48 instead of 200 x 600, images 96 pixels wide instead of 1920) and the same in kind: TOP
has its own beam table and per-pixel poses, both returns exist (a second one behind foliage), cameras
have lens distortion and a rolling shutter, and `lidar_camera_projection` is the rolling-shutter
projection. The known answers (`SyntheticWaymo.truth`: every range-image pixel's true point in its
frame's vehicle frame) are what the official conversion must give back.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from superflow.schemas.errors import ConfigError
from superflow.synth.snapshot import snapshotter
from superflow.synth.transforms import rotation_x, rotation_y
from superflow.synth.waymo_rig import (
    EXPOSURE_S,
    FRAME_S,
    READOUT_S,
    Camera,
    Laser,
    cameras,
    short_lasers,
    top_laser,
)
from superflow.synth.waymo_scene import Pose, camera_projection, render_rolling, simulate_laser
from superflow.synth.waymo_tables import (
    camera_calibration_table,
    camera_image_table,
    lidar_calibration_table,
    range_image_table,
    vehicle_pose_table,
    write_component,
)
from superflow.synth.world import SceneWorld, build_scene_world

logger = logging.getLogger(__name__)

BASE_US = 1_550_083_460_000_000
START_S = 1.0  # scene time of frame 0
LABEL_EVERY = 5
JPEG_QUALITY = 92


@dataclass(frozen=True)
class SyntheticWaymo:
    """What `write_synthetic_waymo` wrote: the root, segment names per split, the known answers
    (`truth[token][(laser, return)]`: (N, 3) float64 true points in the frame's vehicle frame, in the
    row-major order of the range image's valid pixels; `labels[token][return]` TOP's Waymo type of those
    points in the labelled frames), each frame's pose and each camera's (world <-
    vehicle at its mid-readout), the rig, each frame's start (scene seconds) and the wall time."""

    root: Path
    segments: dict[str, tuple[str, ...]]
    truth: dict[str, dict[tuple[int, int], np.ndarray]]
    labels: dict[str, dict[int, np.ndarray]]
    frame_poses: dict[str, np.ndarray]
    camera_poses: dict[str, dict[int, np.ndarray]]
    lasers: tuple[Laser, ...]
    cameras: tuple[Camera, ...]
    frame_start_s: dict[str, float]
    seconds: float

    def split_folder(self, split: str) -> Path:
        return self.root / split


def segment_name(seed: int, index: int) -> str:
    """A segment context name shaped like Waymo's (`<20 digits>_<4>_<3>_<4>_<3>`)."""
    return f"{(seed * 7919 + index * 104729 + 10**19) % 10**20:020d}_{index * 20:04d}_000_{index * 20 + 20:04d}_000"


def vehicle_pose(world: SceneWorld) -> Pose:
    """world <- vehicle at scene time t: the world's ego with a small roll and pitch (road bumps)."""
    def pose(t: float) -> np.ndarray:
        tilt = np.eye(4)
        tilt[:3, :3] = rotation_y(0.008 * np.cos(2.7 * t)) @ rotation_x(0.006 * np.sin(2.1 * t))
        return world.ego.global_from_object(world.curve, t) @ tilt
    return pose


def _camera_rows(world: SceneWorld, prims: object, rig: tuple[Camera, ...], pose: Pose, t0: float, timestamp: int) -> list[dict]:
    rows = []
    for camera in rig:
        rgb = render_rolling(world, prims, camera, pose, t0)  # type: ignore[arg-type]
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        mid = camera.pose_time_s(t0)
        ahead, behind = pose(mid + 0.01), pose(mid - 0.01)
        yaw_rate = (np.arctan2(ahead[1, 0], ahead[0, 0]) - np.arctan2(behind[1, 0], behind[0, 0])) / 0.02
        absolute = (timestamp + (mid - t0) * 1e6) * 1e-6
        rows.append({"timestamp": timestamp, "camera": camera.camera, "jpeg": jpeg.tobytes(), "pose": pose(mid),
                     "pose_timestamp": absolute, "trigger": absolute - READOUT_S / 2, "readout": absolute + READOUT_S / 2,
                     "shutter": EXPOSURE_S, "linear": (ahead[:3, 3] - behind[:3, 3]) / 0.02, "angular": (0.0, 0.0, yaw_rate)})
    return rows


def _segment(folder: Path, name: str, scene: int, *, frames: int, seed: int, lasers: tuple[Laser, ...],
             rig: tuple[Camera, ...], projection: bool, row_group_rows: int, quirks: bool,
             result: dict[str, dict]) -> None:
    """Simulate and write one segment's eight component files; fill `result` with its known answers."""
    world = build_scene_world(seed, scene, START_S + frames * FRAME_S + 1.0)
    snap, pose = snapshotter(world), vehicle_pose(world)
    lidar_rows, pose_rows, seg_rows, proj_rows, camera_rows, stamps = [], [], [], [], [], []
    for k in range(frames):
        t0, timestamp = START_S + k * FRAME_S, BASE_US + scene * 10**9 + k * 100_000
        token, rng = f"{name}/{timestamp}", np.random.default_rng([seed, scene, k, 23])
        prims = snap.at(t0 + FRAME_S / 2)
        stamps.append(timestamp)
        result["poses"][token], result["start"][token] = pose(t0 + FRAME_S / 2), t0
        result["truth"][token] = {}
        for laser in lasers:
            images = simulate_laser(world, prims, laser, pose, t0, rng)
            lidar_rows.append((timestamp, laser.laser, images.images))
            result["truth"][token].update({(laser.laser, r): images.truth[r] for r in (1, 2)})
            if laser.laser != 1:
                continue
            pose_rows.append((timestamp, 1, {1: images.pixel_pose}))
            if k % LABEL_EVERY == 0:
                seg_rows.append((timestamp, 1, images.labels))
                result["labels"][token] = {r: images.labels[r][images.images[r][..., 0] > 0][:, 1] for r in (1, 2)}
            if projection:
                proj_rows.append((timestamp, 1, _projection_images(images.images, images.truth, rig, pose, t0,
                                                                   result["poses"][token])))
        camera_rows += _camera_rows(world, prims, rig, pose, t0, timestamp)
        result["cameras"][token] = {c.camera: pose(c.pose_time_s(t0)) for c in rig}
    groups = np.random.default_rng([seed, scene, 99])
    tables = {"lidar": range_image_table("lidar", name, lidar_rows),
              "lidar_pose": range_image_table("lidar_pose", name, pose_rows),
              "lidar_segmentation": range_image_table("lidar_segmentation", name, seg_rows),
              "vehicle_pose": vehicle_pose_table(name, stamps, [pose(START_S + k * FRAME_S + FRAME_S / 2)
                                                                for k in range(frames)], quirks=quirks),
              "lidar_calibration": lidar_calibration_table(name, [_laser_row(l) for l in lasers]),
              "camera_calibration": camera_calibration_table(name, [_camera_row(c) for c in rig], quirks=quirks),
              "camera_image": camera_image_table(name, camera_rows, quirks=quirks)}
    if projection:
        tables["lidar_camera_projection"] = range_image_table("lidar_camera_projection", name, proj_rows)
    for tag, table in tables.items():
        write_component(folder, tag, name, table, row_group_rows=row_group_rows, rng=groups)


def _projection_images(images: dict[int, np.ndarray], truth: dict[int, np.ndarray], rig: tuple[Camera, ...], pose: Pose,
                       t0: float, world_from_vehicle: np.ndarray) -> dict[int, np.ndarray]:
    """Both returns' (H, W, 6) `lidar_camera_projection` images, from the true points (one projection call)."""
    points = np.concatenate([truth[1], truth[2]])
    projected = camera_projection(rig, points @ world_from_vehicle[:3, :3].T + world_from_vehicle[:3, 3], pose, t0)
    out = {}
    for ret, rows in ((1, projected[:len(truth[1])]), (2, projected[len(truth[1]):])):
        image = np.zeros(images[ret].shape[:2] + (6,), dtype=np.float32)
        image[images[ret][..., 0] > 0] = rows
        out[ret] = image
    return out


def _laser_row(laser: Laser) -> dict:
    """The calibration row: TOP's beam table, or for uniform beams the field's edges (beam i sits at
    min + (i + 0.5) / H * (max - min), so the edges lie half a beam spacing beyond the outer beams)."""
    half = 0.0 if laser.store_values or laser.height < 2 else 0.5 * float(laser.pitches[1] - laser.pitches[0])
    return {"laser": laser.laser, "extrinsic": laser.vehicle_from_lidar, "min": float(laser.pitches.min()) - half,
            "max": float(laser.pitches.max()) + half, "values": laser.pitches if laser.store_values else None}


def _camera_row(camera: Camera) -> dict:
    k, d = camera.intrinsics, camera.distortion
    return {"camera": camera.camera, "f_u": k[0, 0], "f_v": k[1, 1], "c_u": k[0, 2], "c_v": k[1, 2], "k1": d[0], "k2": d[1],
            "p1": d[2], "p2": d[3], "k3": d[4], "extrinsic": camera.vehicle_from_camera, "width": camera.width,
            "height": camera.height, "shutter": 1}


def write_synthetic_waymo(
    out: Path | str,
    *,
    splits: Sequence[tuple[str, int]] = (("training", 2), ("validation", 1)),
    frames: int = 10,
    seed: int = 0,
    top_size: tuple[int, int] = (20, 240),
    short_size: tuple[int, int] = (6, 48),
    image_width: int = 96,
    row_group_rows: int = 4,
    projection: bool = True,
    quirks: bool = False,
) -> SyntheticWaymo:
    """Write the synthetic download under `out`; same arguments -> same files.

    Args:
        splits: (split folder, segments) pairs; segments are numbered across splits (scene i of the world).
        frames: frames per segment, 0.1 s apart.
        top_size, short_size: (rows, columns) of TOP's and the other LiDARs' range images.
        image_width: camera image width (heights keep Waymo's aspect ratios).
        row_group_rows: rows per Parquet row group.
        projection: also write `lidar_camera_projection`.
        quirks: write the repository test files' type departures (float32 vehicle poses, string camera names).

    Raises:
        ConfigError: a count out of range.
    """
    if frames < 1 or not splits or any(n < 1 for _, n in splits) or image_width < 16:
        raise ConfigError(f"synthetic Waymo: frames >= 1, segments >= 1 and image_width >= 16 needed, got "
                          f"frames={frames}, splits={list(splits)}, image_width={image_width}")
    start = time.perf_counter()
    lasers = (top_laser(rows=top_size[0], columns=top_size[1]), *short_lasers(rows=short_size[0], columns=short_size[1]))
    rig = cameras(width=image_width)
    result: dict[str, dict] = {"truth": {}, "labels": {}, "poses": {}, "cameras": {}, "start": {}}
    names: dict[str, tuple[str, ...]] = {}
    scene = 0
    for split, count in splits:
        names[split] = tuple(segment_name(seed, scene + i) for i in range(count))
        for i, name in enumerate(names[split]):
            _segment(Path(out) / split, name, scene + i, frames=frames, seed=seed, lasers=lasers, rig=rig,
                     projection=projection, row_group_rows=row_group_rows, quirks=quirks, result=result)
        scene += count
    seconds = time.perf_counter() - start
    logger.info("synthetic Waymo %s: %s, %d frames each, in %.1f s", out, {s: len(n) for s, n in names.items()},
                frames, seconds)
    return SyntheticWaymo(Path(out), names, result["truth"], result["labels"], result["poses"], result["cameras"],
                          lasers, rig, result["start"], seconds)
