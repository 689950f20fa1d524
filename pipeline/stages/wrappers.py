"""The engine-facing side of every stage: `run_<stage>(ctx) -> StageResult`.

Each wrapper unpacks the unit's inputs, calls its stage's pure core per sample, and packs the result
into `{sample_token: {...arrays...}}` for the engine to store. Per-sample failures of our own error
types quarantine that sample with the reason; anything else is a bug and stops the run.
"""

from __future__ import annotations

import functools
import logging
from typing import Any

import numpy as np

from superflow.pipeline.dag import StageContext, StageResult
from superflow.pipeline.datasets.nuscenes import read_image, read_lidarseg, read_points
from superflow.pipeline.sources import UnitRecords
from superflow.pipeline.stages.calibrate import calibrate, temporal_neighbours
from superflow.pipeline.stages.codec import (
    calibration_from_dict,
    calibration_to_dict,
    pairs_from_dict,
    pairs_to_dict,
    results_from_dict,
    results_to_dict,
    table_from_dict,
    table_to_dict,
)
from superflow.pipeline.stages.features import pool_sample_features
from superflow.pipeline.stages.project import point_pixel_pairs
from superflow.pipeline.stages.sweeps import SweepCloud, dense_cloud
from superflow.pipeline.stages.unify import assign_superpoints, point_counts, superpixel_table
from superflow.pipeline.stages.view_consistency import dominant_instance_classes, with_instance_classes
from superflow.pipeline.superpixels import SuperpixelConfig, make_backend
from superflow.pipeline.superpixels import ground_truth as gt
from superflow.pipeline.superpixels.clusters import BACKEND_NAME as CLUSTERS_BACKEND
from superflow.pipeline.superpixels.clusters import FeatureClustersBackend
from superflow.pipeline.teachers.catalog import TeacherConfig, build_teacher
from superflow.pipeline.errors import StageError
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)


def _readable(unit: UnitRecords, samples: tuple[str, ...], stage: str) -> tuple[list[str], dict[str, str]]:
    """The samples whose records were read, and the others quarantined with their reader error.

    Every stage that reads the dataset meets a bad record itself (a bad calibration row, a missing
    ego pose, a filename outside the dataroot) and records it, rather than trusting that an upstream
    stage already took the sample out.
    """
    quarantined = {t: f"{stage}: {unit.errors.get(t, 'its record could not be read')}"
                   for t in samples if t not in unit.records}
    return [t for t in samples if t in unit.records], quarantined


def run_calibrate(ctx: StageContext) -> StageResult:
    """`calibration`: per sample its geometry arrays and timestamp."""
    unit: UnitRecords = ctx.inputs["dataset"]
    readable, quarantined = _readable(unit, ctx.samples, "calibrate")
    out: dict[str, Any] = {}
    for token in readable:
        record = unit.records[token]
        try:
            entry: dict[str, Any] = calibration_to_dict(calibrate(record, ctx.config["dataset.cameras"]))
        except SuperFlowError as err:
            quarantined[token] = f"calibrate: {err}"
            continue
        entry["timestamp_us"] = np.array([record.timestamp_us], dtype=np.int64)
        out[token] = entry
    return StageResult(outputs={"calibration": out}, quarantined=quarantined)


def run_neighbours(ctx: StageContext) -> StageResult:
    """`neighbours`: per sample the tokens of the keyframes nearest to t - dt and t + dt ("" if none).

    A stage of its own, so that changing `calibrate.dt_s` re-runs only this and `write`. A sample whose
    record is bad is quarantined here too and is nobody's neighbour: its neighbours lose that side.
    """
    unit: UnitRecords = ctx.inputs["dataset"]
    tokens, quarantined = _readable(unit, ctx.samples, "neighbours")
    times = np.array([unit.records[t].timestamp_us for t in tokens], dtype=np.int64)
    prev, nxt = temporal_neighbours(times, float(ctx.config["calibrate.dt_s"]))
    out = {
        token: {"prev": tokens[prev[i]] if prev[i] >= 0 else "", "next": tokens[nxt[i]] if nxt[i] >= 0 else ""}
        for i, token in enumerate(tokens)
    }
    return StageResult(outputs={"neighbours": out}, quarantined=quarantined)


@functools.lru_cache(maxsize=2)
def _backend(config: SuperpixelConfig) -> Any:
    return make_backend(config)


def _semantics(config: SuperpixelConfig) -> tuple[bool, int]:
    """(whether the backend gives classes, the size K of its class id space)."""
    if config.backend == gt.BACKEND_NAME:
        return True, gt.NUM_CLASSES
    if config.backend == CLUSTERS_BACKEND:
        return True, int(config.feature_clusters.k)
    backend = _backend(config)
    return bool(backend.semantic), int(getattr(backend, "num_classes", 0) or 0)


def _sample_superpixels(unit: UnitRecords, record: Any, channels: tuple[str, ...], config: SuperpixelConfig,
                        clusters: Any = None) -> list:
    by_channel = {c.channel: c for c in record.cameras}
    cams = [by_channel[c] for c in channels]
    if config.backend == gt.BACKEND_NAME:
        reader = unit.reader
        return gt.ground_truth_superpixels(reader.dataroot, reader.version, [c.sample_data_token for c in cams],
                                           reader.labels16)
    images = [read_image(c.image_path, width=c.width, height=c.height) for c in cams]
    if config.backend == CLUSTERS_BACKEND:
        if clusters is None:
            raise StageError("feature_clusters: the dataset's clusters were not fitted; run the pipeline through run_preprocess")
        model, teacher = clusters  # the dataset's fitted centres (pipeline/stages/clusters.py)
        return FeatureClustersBackend(_teacher(teacher), model.centroids).batch(images)
    return _backend(config).batch(images)


def run_superpixels(ctx: StageContext) -> StageResult:
    """`superpixels`: per sample the per-camera superpixel maps, areas and (semantic) classes.

    `clusters` (an external input) is the dataset's fitted k-means for `feature_clusters`, else None.
    """
    unit: UnitRecords = ctx.inputs["dataset"]
    config: SuperpixelConfig = ctx.config["superpixels"]
    channels = tuple(ctx.config["dataset.cameras"])
    out: dict[str, Any] = {}
    readable, quarantined = _readable(unit, ctx.samples, "superpixels")
    for token in readable:
        record = unit.records[token]
        try:
            results = _sample_superpixels(unit, record, channels, config, ctx.inputs["clusters"])
        except SuperFlowError as err:
            quarantined[token] = f"superpixels: {err}"
            continue
        out[token] = results_to_dict(results)
    return StageResult(outputs={"superpixels": out}, quarantined=quarantined)


def run_project(ctx: StageContext) -> StageResult:
    """`points` (keyframe cloud and 16-class labels) and `pairs` (point-to-pixel pairs)."""
    unit: UnitRecords = ctx.inputs["dataset"]
    calibration = ctx.inputs["calibration"]
    points: dict[str, Any] = {}
    pairs: dict[str, Any] = {}
    readable, quarantined = _readable(unit, ctx.samples, "project")
    for token in readable:
        record = unit.records[token]
        try:
            cloud = read_points(record.lidar_path)
            if record.lidarseg_path is not None:
                label = unit.reader.labels16(read_lidarseg(record.lidarseg_path, cloud.shape[0]))
            else:
                label = np.zeros(cloud.shape[0], dtype=np.uint8)
        except SuperFlowError as err:
            quarantined[token] = f"project: {err}"
            continue
        cameras = calibration_from_dict(calibration[token]).cameras()
        points[token] = {
            "xyz": np.ascontiguousarray(cloud[:, :3]),
            "intensity": np.ascontiguousarray(cloud[:, 3]),
            "ring": cloud[:, 4].astype(np.uint8),
            "label": label.astype(np.uint8),
        }
        pairs[token] = pairs_to_dict(point_pixel_pairs(cloud[:, :3], cameras))
    return StageResult(outputs={"points": points, "pairs": pairs}, quarantined=quarantined)


def run_unify(ctx: StageContext) -> StageResult:
    """`superpoints`: the sample's unified superpixel table and a superpoint id per keyframe point.

    With semantic superpixels and `unify.view_consistency`, the minority instances of overlapping views
    first take their dominant instance's class (`view_consistency.py`); the new class of every instance
    is stored as `instance_class` (one array per camera), which sweeps and features apply in turn.
    """
    semantic, num_classes = _semantics(ctx.config["superpixels"])
    aligned = semantic and bool(ctx.config["unify.view_consistency"])
    out: dict[str, Any] = {}
    for token in ctx.samples:
        results = results_from_dict(ctx.inputs["superpixels"][token])
        n = int(ctx.inputs["points"][token]["xyz"].shape[0])
        pairs = pairs_from_dict(ctx.inputs["pairs"][token])
        instance_class = dominant_instance_classes(n, pairs, results) if aligned else None
        if instance_class is not None:
            results = with_instance_classes(results, instance_class)
        table = superpixel_table(results, semantic=semantic, num_classes=num_classes,
                                 view_consistency=bool(ctx.config["unify.view_consistency"]))
        superpoint = assign_superpoints(n, pairs, results, table)
        entry = table_to_dict(table)
        entry["superpoint"] = superpoint
        entry["point_count"] = point_counts(superpoint, len(table))
        if instance_class is not None:
            entry["instance_class"] = instance_class
        out[token] = entry
    return StageResult(outputs={"superpoints": out})


def _aligned_results(superpixels: dict[str, Any], superpoints: dict[str, Any]) -> list:
    """A sample's superpixels as `unify` left them: with its view-consistent classes where it stored any."""
    results = results_from_dict(superpixels)
    classes = superpoints.get("instance_class")
    return with_instance_classes(results, classes) if classes is not None else results


def run_sweeps(ctx: StageContext) -> StageResult:
    """`dense`: keyframe + K previous sweeps in the keyframe frame, with superpoints."""
    unit: UnitRecords = ctx.inputs["dataset"]
    k = int(ctx.config["sweeps.num_sweeps"])
    out: dict[str, Any] = {}
    readable, quarantined = _readable(unit, ctx.samples, "sweeps")
    for token in readable:
        record = unit.records[token]
        cal = calibration_from_dict(ctx.inputs["calibration"][token])
        key = ctx.inputs["points"][token]
        keyframe = np.column_stack([key["xyz"], key["intensity"], key["ring"].astype(np.float32)]).astype(np.float32)
        try:
            sweeps = [SweepCloud(read_points(s.path), s.lidar_from_sweep, s.time_lag_s) for s in record.sweeps[:k]]
        except SuperFlowError as err:
            quarantined[token] = f"sweeps: {err}"
            continue
        results = _aligned_results(ctx.inputs["superpixels"][token], ctx.inputs["superpoints"][token])
        table = table_from_dict(ctx.inputs["superpoints"][token])
        # The keyframe's own points were projected and assigned by project/unify: reuse their ids.
        dense = dense_cloud(keyframe, sweeps, cal.cameras(), results, table,
                            keyframe_superpoint=ctx.inputs["superpoints"][token]["superpoint"])
        out[token] = {"xyz": dense.xyz, "intensity": dense.intensity, "time_lag_s": dense.time_lag_s,
                      "superpoint": dense.superpoint, "num_sweeps": np.array([len(sweeps)], dtype=np.int32)}
    return StageResult(outputs={"dense": out}, quarantined=quarantined)


@functools.lru_cache(maxsize=1)
def _teacher(config: TeacherConfig) -> Any:
    return build_teacher(config)


def run_features(ctx: StageContext) -> StageResult:
    """`features`: per sample the teacher features pooled over each unified superpixel."""
    unit: UnitRecords = ctx.inputs["dataset"]
    features = ctx.config["features"]
    teacher = _teacher(features.teacher)
    channels = tuple(ctx.config["dataset.cameras"])
    out: dict[str, Any] = {}
    readable, quarantined = _readable(unit, ctx.samples, "features")
    for token in readable:
        by_channel = {c.channel: c for c in unit.records[token].cameras}
        try:
            images = [read_image(by_channel[c].image_path) for c in channels]
        except SuperFlowError as err:
            quarantined[token] = f"features: {err}"
            continue
        results = _aligned_results(ctx.inputs["superpixels"][token], ctx.inputs["superpoints"][token])
        table = table_from_dict(ctx.inputs["superpoints"][token])
        pooled = pool_sample_features(teacher, images, results, table, align_corners=features.align_corners)
        out[token] = {"pooled": pooled.astype(np.float16)}
    meta = {"teacher": teacher.name, "feature_dim": int(teacher.feature_dim)}
    return StageResult(outputs={"features": {"meta": meta, "samples": out}}, quarantined=quarantined)
