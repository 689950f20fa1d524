"""Simulate one scene and write its files and nuScenes records.

Timeline: the LiDAR sweeps every 50 ms from the scene start; 9 lead-in sweeps come before the first
keyframe (so every keyframe has sweeps behind it, as in nuScenes), then every 10th sweep is a keyframe.
A non-key sweep belongs to the next keyframe's sample (the devkit interpolates boxes between the
previous sample and that one). Cameras are written at keyframes only, each at its own trigger time.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from superflow.pipeline.base.errors import DataFileError
from superflow.synth import ground_truth as gt
from superflow.synth import tables as tb
from superflow.synth.categories import CATEGORY_NAMES, RAW_INDEX, is_thing
from superflow.synth.config import SynthConfig
from superflow.synth.render import render_camera, simulate_sweep
from superflow.synth.rig import LIDAR_CHANNEL, SWEEP_PERIOD_US, SensorRig
from superflow.synth.snapshot import SceneSnapshotter, snapshotter
from superflow.synth.tokens import make_token
from superflow.pipeline.base.geometry import transform_from
from superflow.synth.transforms import pose_record
from superflow.synth.world import SceneWorld, build_scene_world
from superflow.schemas.atomic import atomic_write_bytes

logger = logging.getLogger(__name__)

LEAD_IN_SWEEPS = 9
SWEEPS_PER_KEYFRAME = 10
BASE_TIMESTAMP_US = 1_533_151_600_000_000
ANNOTATION_RANGE_M = 70.0


@dataclass(frozen=True)
class RigRays:
    """Precomputed sensor-frame ray grids: LiDAR (B, A, 3) and one (H, W, 3) grid per camera."""

    lidar: np.ndarray
    cameras: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class SceneSummary:
    """What one scene produced: counts and the mean number of points per sweep."""

    name: str
    sweeps: int
    keyframes: int
    camera_images: int
    mean_points_per_sweep: float
    seconds: float


@dataclass(frozen=True)
class _Scene:
    config: SynthConfig
    rig: SensorRig
    rays: RigRays
    index: int
    world: SceneWorld
    snap: SceneSnapshotter
    logfile: str
    base_us: int
    calib: dict[str, tb.Record]

    def token(self, *parts: object) -> str:
        return make_token(self.config.seed, *parts[:1], self.index, *parts[1:])

    def t(self, timestamp: int) -> float:
        return (timestamp - self.base_us) * 1e-6

    def ego(self, timestamp: int) -> np.ndarray:
        return self.world.ego.global_from_object(self.world.curve, self.t(timestamp))


def sweep_count(keyframes: int) -> int:
    """LiDAR sweeps in a scene with `keyframes` keyframes."""
    return LEAD_IN_SWEEPS + SWEEPS_PER_KEYFRAME * (keyframes - 1) + 1


def _done(config: SynthConfig, *paths: Path) -> bool:
    return config.skip_existing and all(p.is_file() for p in paths)


def _write_cameras(sc: _Scene, tables: dict[str, list[tb.Record]], lidar_ts: int, key: int, sample_token: str,
                   chains: dict[str, list[tb.Record]]) -> None:
    """Render and record the six camera images of keyframe `key`."""
    out = sc.config.out
    for camera, rays in zip(sc.rig.cameras, sc.rays.cameras):
        ts = lidar_ts + camera.trigger_offset_us
        sd_token = sc.token("sample_data", camera.channel, key)
        filename = f"samples/{camera.channel}/{sc.logfile}__{camera.channel}__{ts}.jpg"
        gt_paths = gt.camera_gt_paths(out, sc.config.version, sd_token)
        global_from_ego = sc.ego(ts)
        if not _done(sc.config, out / filename, *gt_paths):
            frame = render_camera(camera, rays, global_from_ego @ camera.ego_from_camera, sc.snap.at(sc.t(ts)), sc.world.layout)
            ok, jpeg = cv2.imencode(".jpg", frame.rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, sc.config.jpeg_quality])
            if not ok:
                raise DataFileError(f"could not encode {filename}; check the image size {camera.width}x{camera.height}")
            atomic_write_bytes(out / filename, jpeg.tobytes())
            for path, image in zip(gt_paths, (frame.raw_class, frame.instance, gt.depth_to_png(frame.depth))):
                atomic_write_bytes(path, gt.encode_png(image))
        pose_token = sc.token("ego_pose", camera.channel, key)
        tables["ego_pose"].append(tb.ego_pose_record(pose_token, ts, global_from_ego))
        record = tb.sample_data_record(sd_token, sample_token=sample_token, ego_pose_token=pose_token,
                                       calibrated_sensor_token=sc.calib[camera.channel]["token"], timestamp=ts,
                                       fileformat="jpg", is_key_frame=True, width=camera.width, height=camera.height,
                                       filename=filename)
        chains[camera.channel].append(record)


def _lidar_sweep(sc: _Scene, tables: dict[str, list[tb.Record]], i: int, sample_token: str, key: bool) -> tuple[tb.Record, np.ndarray | None, int]:
    """Simulate (or reuse) sweep `i`; returns its record, the object ids of a keyframe's points and the point count."""
    out, version = sc.config.out, sc.config.version
    ts = sc.base_us + i * SWEEP_PERIOD_US
    sd_token = sc.token("sample_data", LIDAR_CHANNEL, i)
    filename = f"{'samples' if key else 'sweeps'}/{LIDAR_CHANNEL}/{sc.logfile}__{LIDAR_CHANNEL}__{ts}.pcd.bin"
    label_name = f"lidarseg/{version}/{sd_token}_lidarseg.bin"
    key_paths = (out / label_name, gt.lidar_gt_path(out, version, sd_token)) if key else ()
    global_from_ego = sc.ego(ts)
    instances: np.ndarray | None = None
    if _done(sc.config, out / filename, *key_paths):
        count = (out / filename).stat().st_size // 20
        if key:
            instances = gt.load_lidar_instances(out, version, sd_token)
    else:
        rng = np.random.default_rng([sc.config.seed, sc.index, i, 11])
        sweep = simulate_sweep(sc.rig.lidar, sc.rays.lidar, global_from_ego @ sc.rig.lidar.ego_from_lidar,
                               sc.snap.at(sc.t(ts)), sc.world.layout, rng, sc.config.lidar_range_noise_m)
        atomic_write_bytes(out / filename, sweep.points.tobytes())
        count = len(sweep.points)
        if key:
            atomic_write_bytes(out / label_name, sweep.raw_class.tobytes())
            atomic_write_bytes(key_paths[1], sweep.instance.tobytes())
            instances = sweep.instance
    if key:
        # The devkit looks lidarseg records up by the sample_data token, so they share it (as in nuScenes).
        tables["lidarseg"].append({"token": sd_token, "filename": label_name,
                                   "sample_data_token": sd_token})
    pose_token = sc.token("ego_pose", LIDAR_CHANNEL, i)
    tables["ego_pose"].append(tb.ego_pose_record(pose_token, ts, global_from_ego))
    record = tb.sample_data_record(sd_token, sample_token=sample_token, ego_pose_token=pose_token,
                                   calibrated_sensor_token=sc.calib[LIDAR_CHANNEL]["token"], timestamp=ts,
                                   fileformat="pcd", is_key_frame=key, width=0, height=0, filename=filename)
    return record, instances, count


def _annotate(sc: _Scene, lidar_ts: int, sample_token: str, instances: np.ndarray,
              per_object: dict[int, list[tb.Record]]) -> None:
    """Boxes at the keyframe's LiDAR time for every thing near the ego that the LiDAR hit."""
    seed = sc.config.seed
    counts = np.bincount(instances, minlength=len(sc.world.objects) + 1)
    ego_xy = sc.ego(lidar_ts)[:2, 3]
    for obj in sc.world.objects:
        if not is_thing(obj.raw_class) or counts[obj.object_id] == 0:
            continue
        pose = obj.global_from_object(sc.world.curve, sc.t(lidar_ts))
        if np.linalg.norm(pose[:2, 3] - ego_xy) > ANNOTATION_RANGE_M:
            continue
        length, width, height = obj.size_lwh
        box = pose @ transform_from(np.eye(3), [0.0, 0.0, height / 2.0])
        n = int(counts[obj.object_id])
        per_object.setdefault(obj.object_id, []).append(tb.annotation_record(
            sc.token("sample_annotation", obj.object_id, lidar_ts), sample_token=sample_token,
            instance_token=sc.token("instance", obj.object_id), global_from_box=box,
            size_wlh=[float(width), float(length), float(height)],
            attribute_tokens=[tb.attribute_token(seed, obj.attribute)] if obj.attribute else [],
            visibility_token=tb.visibility_token(n), num_lidar_pts=n))


def _instances(sc: _Scene, tables: dict[str, list[tb.Record]], per_object: dict[int, list[tb.Record]]) -> None:
    for object_id in sorted(per_object):
        anns = per_object[object_id]
        tb.link(anns)
        tables["sample_annotation"].extend(anns)
        tables["instance"].append({"token": sc.token("instance", object_id),
                                   "category_token": tb.category_token(sc.config.seed, sc.world.objects[object_id - 1].raw_class),
                                   "nbr_annotations": len(anns), "first_annotation_token": anns[0]["token"],
                                   "last_annotation_token": anns[-1]["token"]})


def _tracks(sc: _Scene, samples: list[tb.Record], annotated: set[int], scene_token: str) -> dict[str, Any]:
    objects = []
    for obj in sc.world.objects:
        entry: dict[str, Any] = {"object_id": obj.object_id, "raw_class": obj.raw_class,
                                 "category": CATEGORY_NAMES[obj.raw_class], "size_lwh": list(obj.size_lwh),
                                 "instance_token": sc.token("instance", obj.object_id) if obj.object_id in annotated else None,
                                 "moving": obj.motion is not None, "attribute": obj.attribute, "poses": []}
        for sample in samples:
            t = sc.t(sample["timestamp"])
            translation, rotation = pose_record(obj.global_from_object(sc.world.curve, t))
            # Movers beyond the ends of the road curve are not rendered (their pose is clamped there).
            arc = obj.motion.arc_length(t)[0] if obj.motion is not None else 0.0
            present = obj.motion is None or sc.world.curve.s_min <= arc <= sc.world.curve.s_max
            entry["poses"].append({"sample_token": sample["token"], "timestamp": sample["timestamp"],
                                   "translation": translation, "rotation": rotation, "present": bool(present)})
        objects.append(entry)
    return {"scene_token": scene_token, "scene_name": f"scene-{sc.index + 1:04d}", "objects": objects}


def _log_and_map(sc: _Scene, tables: dict[str, list[tb.Record]]) -> str:
    log_token, map_token = sc.token("log"), sc.token("map")
    tables["log"].append({"token": log_token, "logfile": sc.logfile, "vehicle": "superflow-synth",
                          "date_captured": "2018-08-01", "location": f"superflow-synth-town-{sc.index}"})
    filename = f"maps/{map_token}.png"
    if not _done(sc.config, sc.config.out / filename):
        mask = np.where(sc.world.layout.classes == RAW_INDEX["flat.driveable_surface"], 255, 0).astype(np.uint8)
        atomic_write_bytes(sc.config.out / filename, gt.encode_png(mask))
    tables["map"].append({"token": map_token, "log_tokens": [log_token], "category": "semantic_prior", "filename": filename})
    return log_token


def write_scene(config: SynthConfig, rig: SensorRig, rays: RigRays, index: int,
                tables: dict[str, list[tb.Record]]) -> tuple[SceneSummary, dict[str, Any]]:
    """Generate scene `index`, write its data files and append its records to `tables`; returns a
    summary and the scene's entry for `tracks.json`."""
    start = time.perf_counter()
    n_sweeps = sweep_count(config.keyframes)
    world = build_scene_world(config.seed, index, n_sweeps * SWEEP_PERIOD_US * 1e-6)
    calib = tb.calibrated_sensor_records(config.seed, index, rig)
    sc = _Scene(config, rig, rays, index, world, snapshotter(world), f"superflow-synth-s{config.seed}-{index:04d}",
                BASE_TIMESTAMP_US + index * 600_000_000, calib)
    tables["calibrated_sensor"].extend(calib.values())
    log_token, scene_token = _log_and_map(sc, tables), sc.token("scene")
    samples = [{"token": sc.token("sample", k), "timestamp": sc.base_us + (LEAD_IN_SWEEPS + SWEEPS_PER_KEYFRAME * k) * SWEEP_PERIOD_US,
                "prev": "", "next": "", "scene_token": scene_token} for k in range(config.keyframes)]
    tb.link(samples)
    chains: dict[str, list[tb.Record]] = {cam.channel: [] for cam in rig.cameras}
    lidar_chain: list[tb.Record] = []
    per_object: dict[int, list[tb.Record]] = {}
    total_points = 0
    for i in range(n_sweeps):
        key = i >= LEAD_IN_SWEEPS and (i - LEAD_IN_SWEEPS) % SWEEPS_PER_KEYFRAME == 0
        k = max(0, -(-(i - LEAD_IN_SWEEPS) // SWEEPS_PER_KEYFRAME))
        record, instances, count = _lidar_sweep(sc, tables, i, samples[k]["token"], key)
        lidar_chain.append(record)
        total_points += count
        if key and instances is not None:
            _write_cameras(sc, tables, record["timestamp"], k, samples[k]["token"], chains)
            _annotate(sc, record["timestamp"], samples[k]["token"], instances, per_object)
    for chain in (lidar_chain, *chains.values()):
        tb.link(chain)
        tables["sample_data"].extend(chain)
    tables["sample"].extend(samples)
    _instances(sc, tables, per_object)
    name = f"scene-{index + 1:04d}"
    tables["scene"].append({"token": scene_token, "log_token": log_token, "nbr_samples": len(samples),
                            "first_sample_token": samples[0]["token"], "last_sample_token": samples[-1]["token"],
                            "name": name, "description": f"Synthetic SuperFlow scene {index} (seed {config.seed})."})
    seconds = time.perf_counter() - start
    summary = SceneSummary(name, n_sweeps, len(samples), 6 * len(samples), total_points / n_sweeps, seconds)
    logger.info("%s: %d sweeps, %d keyframes, %.0f points/sweep in %.1f s", name, n_sweeps, len(samples),
                summary.mean_points_per_sweep, seconds)
    return summary, _tracks(sc, samples, set(per_object), scene_token)
