"""Benchmark: the preprocessing pipeline per stage, against a SLidR-style baseline, at real sizes.

World: `superflow.synth` at nuScenes sizes (six 1600x900 cameras, 32-beam LiDAR at ~32k
points a sweep), one scene of `--samples` keyframes, generated once into `--world` and reused.

Ours: every stage wrapper timed directly, unit by unit, doing what the engine's task does (read the
unit's inputs from the work store, run the stage, store its outputs), in this process with one thread
and a fresh output folder each pass; wall-clock and CPU time per part. The CPU figures are the headline:
other jobs on a shared machine stretch wall-clock time, not CPU time. One `run_preprocess` (sync
scheduler) runs first as warm-up and as a check of the harness against the engine's `RunSummary`.
Passes with one sample per work unit separate each stage's fixed cost per unit from its cost per
sample, so the figures can be projected to the default 40-sample units a real run uses.

Baseline (SLidR): per keyframe, decode the six JPEGs and run skimage `slic(image, n_segments=150,
compactness=6, sigma=3.0, start_label=0)` on each full-size image (its superpixel script), then project
the keyframe cloud into each camera through the devkit's four rotate/translate steps and look up the
superpixel of every visible point (its data loader). The baseline's PNG write/read of the superpixels is
left out, and so is the fact that its loader repeats the projection every epoch: both favour it.

Quality: boundary recall (r = 2 px) and achievable segmentation accuracy of both methods' superpixels
against the world's ground-truth raw-class maps (and, as a stricter check, class x object-id maps).

`--source photos`: the same world with six real photographs (scikit-image's astronaut, coffee, chelsea,
rocket, immunohistochemistry, gravel) as the camera images of every sample (`photo_world.py`), in its
own folder (default /tmp/superflow_bench_photo_world). Photographs have no ground truth: quality is the
segment count and the explained colour variation of both methods' superpixels.

Usage:
    .venv/bin/python benchmarks/bench_pipeline.py [--samples 4] [--image-size 1600x900]
        [--source synth|photos] [--world DIR] [--repeats 3] [--cores 16]
"""

from __future__ import annotations

import os

# One thread everywhere, set before numpy / OpenCV / torch create their thread pools.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from skimage.segmentation import slic  # noqa: E402

from superflow.pipeline.dag import ArtifactStore, RunOptions, StageContext  # noqa: E402
from superflow.pipeline.dag.fingerprint import config_slice  # noqa: E402
from superflow.pipeline.dag.stage import normalize_result  # noqa: E402
from superflow.pipeline.dag.units import limit_units  # noqa: E402
from superflow.pipeline.datasets.nuscenes.io import read_image  # noqa: E402
from superflow.pipeline.datasets.nuscenes.reader import NuScenesReader  # noqa: E402
from superflow.pipeline.datasets.nuscenes.tables import NuScenesTables, load_tables  # noqa: E402
from superflow.pipeline.base.geometry import rotation_from_quaternion  # noqa: E402
from superflow.pipeline.run.graph import STAGES, STORED_TYPES  # noqa: E402
from superflow.pipeline.dag.stage import SampleLoader  # noqa: E402
from superflow.pipeline.run.outputs import GroupSink  # noqa: E402
from superflow.pipeline.stages import superpixels as superpixels_stage  # noqa: E402
from superflow.pipeline.run.preprocess import (  # noqa: E402
    WORK_DIR, open_dataset, open_run_dataset, plan_units, run_externals, run_preprocess)
from superflow.pipeline.run.settings import DatasetConfig, PipelineConfig, UnitsConfig  # noqa: E402
from superflow.pipeline.superpixels.quality import achievable_segmentation_accuracy, boundary_recall  # noqa: E402
from superflow.synth.config import SynthConfig, parse_image_size  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402
from superflow.synth.ground_truth import load_camera_gt  # noqa: E402

NUSCENES_KEYFRAMES = 34_149
NUSCENES_IMAGES = 204_894
DEFAULT_UNIT_SAMPLES = UnitsConfig().max_samples
VERSION = "v1.0-trainval"
WORLD_MARKER = "bench_world.json"
IMAGE_STAGES = ("superpixels",)
# The superpixels stage also runs the teacher on the images it decoded and sums its maps over the
# superpixels; the harness times that share separately ("teacher": the forward pass and the sums), so
# "superpixels" is decoding + segmenting, the part SLidR also runs.
TEACHER = "teacher"
TEACHER_STAGES = (TEACHER, "features")
# Every other stage (calibrate, project, unify, sweeps, write, ...): "projection + sweeps + write".
GEOMETRY_STAGES = tuple(s.name for s in STAGES if s.name not in IMAGE_STAGES + TEACHER_STAGES)


# ----- the world --------------------------------------------------------------------------------
def ensure_world(path: Path, samples: int, width: int, height: int, azimuth_steps: int = 1088) -> Path:
    """A one-scene world of at least `samples` keyframes at `path`, generated unless one with these
    settings is already there (a marker file records them; the benchmarks use its first `samples`
    keyframes). Refuses to overwrite a folder it did not make."""
    settings = {"scenes": 1, "keyframes": samples, "width": width, "height": height,
                "azimuth_steps": azimuth_steps, "version": VERSION}
    marker = path / WORLD_MARKER
    if marker.is_file():
        found = json.loads(marker.read_text())
        if found.get("keyframes", 0) >= samples and {**found, "keyframes": samples} == settings:
            return path
    if path.exists() and any(path.iterdir()):
        if not marker.is_file():
            raise SystemExit(f"{path} exists and is not a benchmark world (no {WORLD_MARKER}); pick another --world")
        shutil.rmtree(path)
    print(f"generating the world ({samples} keyframes at {width}x{height}) into {path} ...", flush=True)
    summary = generate_world(SynthConfig(out=path, scenes=1, keyframes=samples, image_width=width,
                                         image_height=height, azimuth_steps=azimuth_steps, version=VERSION))
    marker.write_text(json.dumps(settings))
    print(f"  {summary.seconds:.0f} s, {summary.scenes[0].mean_points_per_sweep:.0f} points a sweep", flush=True)
    return path


def pipeline_config(world: Path, unit_samples: int) -> PipelineConfig:
    return PipelineConfig(dataset=DatasetConfig(dataroot=str(world), version=VERSION),
                          units=UnitsConfig(max_samples=unit_samples))


# ----- ours ---------------------------------------------------------------------------------------
PARTS = ("read", "run", "write")


@dataclass(frozen=True)
class StageTimes:
    """Per stage and part ("read" its inputs, "run" the stage, "write" its outputs) the summed
    (wall, CPU) seconds of one pass over the units, and how many samples and units it covered."""

    seconds: dict[str, dict[str, tuple[float, float]]]
    samples: int
    units: int

    def per_sample(self, stage: str, clock: int, parts: tuple[str, ...] = PARTS) -> float:
        """Seconds per sample of `stage` (clock 0 = wall, 1 = CPU)."""
        return sum(self.seconds[stage][p][clock] for p in parts) / self.samples


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def time_stages(config: PipelineConfig, out: Path, limit: int) -> StageTimes:
    """Run every stage on every unit as the engine's task does (load the upstream outputs from the work
    store, run the stage: its core reads the run's inputs through the input side, so "run" includes
    decoding the images; store its outputs, the shard through the run's sink), timing each part with
    the wall clock and with this process's CPU time: on a shared machine the CPU time is the steadier
    figure. Only the first `limit` samples are run, as `RunOptions.limit` would."""
    shutil.rmtree(out, ignore_errors=True)
    config, dataset = open_run_dataset(config)
    all_units = plan_units(config, dataset)
    units = limit_units(all_units, limit)
    store = ArtifactStore(out / WORK_DIR, types=STORED_TYPES)
    externals, _ = run_externals(config, out, all_units, dataset)
    sink = GroupSink(str(out))
    producer = {name: stage.name for stage in STAGES for name in stage.outputs}
    totals = {s.name: {p: [0.0, 0.0] for p in PARTS} for s in STAGES}
    totals[TEACHER] = {p: [0.0, 0.0] for p in PARTS}
    for unit in units:
        for stage in STAGES:
            marks = [_now()]
            loaded: dict[str, dict[str, Any]] = {}
            inputs: dict[str, Any] = {}
            for name in stage.inputs:
                if name in externals:
                    ext = externals[name]
                    inputs[name] = SampleLoader(ext.load, unit) if ext.per_sample else ext.load(unit)
                    if name == TEACHER:
                        inputs[name] = TimedTeacher(inputs[name])
                else:  # as the engine's task: only the outputs this stage reads
                    inputs[name] = store.read_outputs(producer[name], unit.unit_id, [name])[name]
            marks.append(_now())
            ctx = StageContext(unit=unit, samples=unit.samples, inputs=inputs,
                               config=config_slice(config, stage.config_keys, stage=stage.name))
            with _sums_timed_by(inputs.get(TEACHER)):
                result = normalize_result(stage, ctx, stage.run(ctx))
            if result.quarantined:
                raise SystemExit(f"stage {stage.name} quarantined samples: {dict(result.quarantined)}")
            marks.append(_now())
            outputs = dict(result.outputs)
            if "shard" in outputs:
                sink.write(unit, outputs.pop("shard"))
            store.write_outputs(stage.name, unit.unit_id, outputs)
            marks.append(_now())
            if isinstance(inputs.get(TEACHER), TimedTeacher):  # carve the teacher's share out of the stage's run
                for clock in (0, 1):
                    totals[TEACHER]["run"][clock] += inputs[TEACHER].seconds[clock]
                    totals[stage.name]["run"][clock] -= inputs[TEACHER].seconds[clock]
            del ctx, inputs, loaded, result, outputs
            for part, (a, b) in zip(PARTS, zip(marks, marks[1:])):
                totals[stage.name][part][0] += b[0] - a[0]
                totals[stage.name][part][1] += b[1] - a[1]
    seconds = {s: {p: (v[0], v[1]) for p, v in parts.items()} for s, parts in totals.items()}
    return StageTimes(seconds, sum(len(u.samples) for u in units), len(units))


class TimedTeacher:
    """A teacher that adds up the (wall, CPU) seconds spent in it (preprocess and forward pass, and the
    feature sums of the superpixels stage, `_sums_timed_by`)."""

    def __init__(self, teacher: Any) -> None:
        self.teacher = teacher
        self.seconds = [0.0, 0.0]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.teacher, name)

    def _timed(self, fn: Any, *args: Any) -> Any:
        wall, cpu = _now()
        try:
            return fn(*args)
        finally:
            wall2, cpu2 = _now()
            self.seconds[0] += wall2 - wall
            self.seconds[1] += cpu2 - cpu

    def preprocess(self, image: Any) -> Any:
        return self._timed(self.teacher.preprocess, image)

    def __call__(self, batch: Any) -> Any:
        return self._timed(self.teacher, batch)


@contextlib.contextmanager
def _sums_timed_by(teacher: Any) -> Iterator[None]:
    """While the superpixels stage runs: its teacher-feature sums are timed as the teacher's share."""
    if not isinstance(teacher, TimedTeacher):
        yield
        return
    original = superpixels_stage.segment_feature_sums
    superpixels_stage.segment_feature_sums = lambda *args, **kwargs: teacher._timed(partial(original, **kwargs), *args)
    try:
        yield
    finally:
        superpixels_stage.segment_feature_sums = original


def median_times(runs: list[StageTimes]) -> StageTimes:
    """Per stage, part and clock the median over runs of the same units."""
    first = runs[0]
    seconds = {s: {p: (statistics.median(r.seconds[s][p][0] for r in runs),
                       statistics.median(r.seconds[s][p][1] for r in runs)) for p in PARTS} for s in first.seconds}
    return StageTimes(seconds, first.samples, first.units)


def fixed_and_marginal(together: StageTimes, apart: StageTimes, clock: int) -> dict[str, tuple[float, float]]:
    """Per stage (fixed seconds per unit, seconds per sample) from a pass with all n samples in one unit
    (F + n m) and one with a unit per sample (n F + n m); clipped at 0 against timing noise."""
    n = together.samples
    out: dict[str, tuple[float, float]] = {}
    for stage in together.seconds:
        one, each = together.per_sample(stage, clock) * n, apart.per_sample(stage, clock) * n
        fixed = max(0.0, (each - one) / (n - 1)) if n > 1 else 0.0
        out[stage] = (fixed, max(0.0, (one - fixed) / n))
    return out


def stored_superpixels(out: Path, config: PipelineConfig, limit: int) -> dict[str, list[np.ndarray]]:
    """The pipeline's own per-camera superpixel maps, read back from its work store."""
    store = ArtifactStore(out / WORK_DIR, types=STORED_TYPES)
    maps: dict[str, list[np.ndarray]] = {}
    for unit in limit_units(plan_units(config, open_dataset(config)), limit):
        for token, entry in store.read_outputs("superpixels", unit.unit_id)["superpixels"].items():
            maps[token] = [r.segments for r in entry.results]
    return maps


# ----- the SLidR-style baseline -------------------------------------------------------------------
def _rotation(record: dict) -> np.ndarray:
    return rotation_from_quaternion(record["rotation"])


def slidr_projection(tables: NuScenesTables, lidar_token: str, camera_tokens: list[str],
                     segments: list[np.ndarray]) -> np.ndarray:
    """SLidR's loader, per camera: copy the cloud, lidar -> ego -> global -> ego(cam) -> camera in four
    rotate/translate steps, perspective divide, the devkit's mask, then each kept point's superpixel.

    Returns:
        (P, 3) int64 rows (point index, camera, superpixel id).
    """
    lidar_sd = tables.sample_data[lidar_token]
    cloud = np.fromfile(tables.table_root.parent / lidar_sd["filename"], dtype=np.float32).reshape(-1, 5).T
    rows = []
    for camera, (cam_token, seg) in enumerate(zip(camera_tokens, segments)):
        cam_sd = tables.sample_data[cam_token]
        pc = cloud[:3].copy()
        cs = tables.calibrated_sensor[lidar_sd["calibrated_sensor_token"]]
        pc = _rotation(cs) @ pc + np.asarray(cs["translation"])[:, None]
        pose = tables.ego_pose[lidar_sd["ego_pose_token"]]
        pc = _rotation(pose) @ pc + np.asarray(pose["translation"])[:, None]
        pose = tables.ego_pose[cam_sd["ego_pose_token"]]
        pc = _rotation(pose).T @ (pc - np.asarray(pose["translation"])[:, None])
        cs = tables.calibrated_sensor[cam_sd["calibrated_sensor_token"]]
        pc = _rotation(cs).T @ (pc - np.asarray(cs["translation"])[:, None])
        depth = pc[2]
        view = np.asarray(cs["camera_intrinsic"]) @ pc
        uv = view[:2] / view[2:3]
        height, width = seg.shape
        mask = (depth > 1.0) & (uv[0] > 1) & (uv[0] < width - 1) & (uv[1] > 1) & (uv[1] < height - 1)
        index = np.flatnonzero(mask)
        pixels = np.round(uv[:, index]).astype(np.int64)
        rows.append(np.stack([index, np.full(index.shape, camera), seg[pixels[1], pixels[0]]], axis=1))
    return np.concatenate(rows)


@dataclass(frozen=True)
class BaselineSample:
    """(wall, CPU) seconds of one keyframe's superpixels and projection, and its superpixel maps."""

    superpixels: tuple[float, float]
    projection: tuple[float, float]
    segments: list[np.ndarray]

    def total(self, clock: int) -> float:
        return self.superpixels[clock] + self.projection[clock]


def slidr_sample(tables: NuScenesTables, reader: NuScenesReader, token: str,
                 channels: tuple[str, ...]) -> BaselineSample:
    cameras = {c.channel: c for c in reader.keyframe(token).cameras}
    start = _now()
    segments = [slic(read_image(cameras[c].image_path), n_segments=150, compactness=6, sigma=3.0, start_label=0)
                for c in channels]
    middle = _now()
    slidr_projection(tables, tables.key_data[token]["LIDAR_TOP"], [cameras[c].sample_data_token for c in channels],
                     segments)
    end = _now()
    return BaselineSample((middle[0] - start[0], middle[1] - start[1]), (end[0] - middle[0], end[1] - middle[1]),
                          segments)


# ----- quality ------------------------------------------------------------------------------------
def quality(world: Path, reader: NuScenesReader, maps: dict[str, list[np.ndarray]],
            channels: tuple[str, ...]) -> dict[str, float]:
    """Mean BR@2px and ASA over all images, against raw-class maps and class x object-id maps."""
    scores: dict[str, list[float]] = {"br_class": [], "asa_class": [], "br_object": [], "asa_object": []}
    for token, segments in maps.items():
        cameras = {c.channel: c for c in reader.keyframe(token).cameras}
        for channel, seg in zip(channels, segments):
            gt = load_camera_gt(world, VERSION, cameras[channel].sample_data_token)
            objects = gt.raw_class.astype(np.int64) * 65536 + gt.instance
            seg = np.asarray(seg, dtype=np.int64)
            scores["br_class"].append(boundary_recall(seg, gt.raw_class, tolerance=2))
            scores["asa_class"].append(achievable_segmentation_accuracy(seg, gt.raw_class))
            scores["br_object"].append(boundary_recall(seg, objects, tolerance=2))
            scores["asa_object"].append(achievable_segmentation_accuracy(seg, objects))
    return {k: statistics.fmean(v) for k, v in scores.items()}


def photo_quality(reader: NuScenesReader, maps: dict[str, list[np.ndarray]],
                  channels: tuple[str, ...]) -> dict[str, float]:
    """Segment counts (mean, min, max) and mean explained colour variation over all images."""
    from photo_world import explained_variation
    counts: list[int] = []
    variation: list[float] = []
    for token, segments in maps.items():
        cameras = {c.channel: c for c in reader.keyframe(token).cameras}
        for channel, seg in zip(channels, segments):
            seg = np.asarray(seg, dtype=np.int64)
            counts.append(int(np.unique(seg).size))
            variation.append(explained_variation(read_image(cameras[channel].image_path), seg))
    return {"segments": statistics.fmean(counts), "min": min(counts), "max": max(counts),
            "ev": statistics.fmean(variation)}


def print_photo_quality(base: dict[str, float], ours: dict[str, float], images: int) -> None:
    print(f"\nsuperpixel quality on the photographs, {images} images (no ground truth: segment counts and "
          "explained colour variation, higher is better)")
    print(f"{'method':22s} {'segments':>9s} {'min':>5s} {'max':>5s} {'EV':>8s}")
    for name, q in (("skimage SLIC (SLidR)", base), ("ours (slic_fast)", ours)):
        print(f"{name:22s} {q['segments']:9.1f} {q['min']:5.0f} {q['max']:5.0f} {q['ev']:8.4f}")
    better = ours["ev"] >= base["ev"] and ours["min"] > 1
    print(f"ours - baseline: EV {ours['ev'] - base['ev']:+.4f}, segments {ours['segments'] - base['segments']:+.1f} "
          f"-> {'equal or better' if better else 'WORSE'}")


# ----- report -------------------------------------------------------------------------------------
def _duration(seconds: float) -> str:
    hours = seconds / 3600
    return f"{hours:.1f} h" if hours < 48 else f"{hours / 24:.1f} d"


@dataclass(frozen=True)
class Figures:
    """The headline numbers on one clock (0 = wall, 1 = CPU), per sample."""

    baseline: float
    baseline_superpixels: float
    baseline_projection: float
    stage: dict[str, float]  # measured, one unit of n samples
    stage_at_default: dict[str, float]  # projected to DEFAULT_UNIT_SAMPLES-sample units
    fixed: dict[str, float]  # per unit

    def ours(self, stages: tuple[str, ...], at_default: bool = False) -> float:
        table = self.stage_at_default if at_default else self.stage
        return sum(table[s] for s in stages)


def figures(baseline: list[BaselineSample], ours: StageTimes, apart: StageTimes, clock: int) -> Figures:
    split = fixed_and_marginal(ours, apart, clock)
    return Figures(
        baseline=statistics.median(b.total(clock) for b in baseline),
        baseline_superpixels=statistics.median(b.superpixels[clock] for b in baseline),
        baseline_projection=statistics.median(b.projection[clock] for b in baseline),
        stage={s: ours.per_sample(s, clock) for s in ours.seconds},
        stage_at_default={s: m + f / DEFAULT_UNIT_SAMPLES for s, (f, m) in split.items()},
        fixed={s: f for s, (f, _) in split.items()},
    )


def print_stages(ours: StageTimes, cpu: Figures, wall: Figures) -> None:
    print(f"\nper stage, ms per sample (median of the passes, one unit of {ours.samples} samples); CPU time split into "
          f"read inputs / run / write outputs; fixed CPU cost per unit and the CPU cost at "
          f"{DEFAULT_UNIT_SAMPLES}-sample units from passes with one sample per unit")
    print(f"{'stage':12s} {'CPU':>8s} {'read':>7s} {'run':>8s} {'write':>7s} {'wall':>8s} {'fixed/unit':>11s} "
          f"{'CPU @40':>8s}")
    for stage in ours.seconds:
        parts = [1e3 * ours.per_sample(stage, 1, (p,)) for p in PARTS]
        print(f"{stage:12s} {1e3 * cpu.stage[stage]:8.1f} {parts[0]:7.1f} {parts[1]:8.1f} {parts[2]:7.1f} "
              f"{1e3 * wall.stage[stage]:8.1f} {1e3 * cpu.fixed[stage]:11.1f} {1e3 * cpu.stage_at_default[stage]:8.1f}")


def print_headline(cpu: Figures, wall: Figures, cameras: int) -> None:
    ours_stages = IMAGE_STAGES + GEOMETRY_STAGES
    print(f"\n{'per sample':36s} {'CPU':>9s} {'wall':>9s}")
    rows = (
        ("baseline (SLidR) s", lambda f: f.baseline),
        (f"  skimage SLIC x{cameras} (decode incl.) s", lambda f: f.baseline_superpixels),
        ("  projection s", lambda f: f.baseline_projection),
        ("ours s (superpixels..write)", lambda f: f.ours(ours_stages)),
        (f"ours s at {DEFAULT_UNIT_SAMPLES}-sample units", lambda f: f.ours(ours_stages, True)),
        ("ratio baseline / ours", lambda f: f.baseline / f.ours(ours_stages)),
        (f"ratio at {DEFAULT_UNIT_SAMPLES}-sample units", lambda f: f.baseline / f.ours(ours_stages, True)),
        ("superpixels alone: ratio", lambda f: f.baseline_superpixels / f.stage["superpixels"]),
        (f"superpixels an image ms (at {DEFAULT_UNIT_SAMPLES})", lambda f: 1e3 * f.ours(IMAGE_STAGES, True) / cameras),
        ("teacher + features s (demo teacher)", lambda f: f.ours(TEACHER_STAGES)),
        ("projection + sweeps + write ms", lambda f: 1e3 * f.ours(GEOMETRY_STAGES)),
        (f"  at {DEFAULT_UNIT_SAMPLES}-sample units ms", lambda f: 1e3 * f.ours(GEOMETRY_STAGES, True)),
        ("  project + sweeps + write alone ms", lambda f: 1e3 * f.ours(("project", "sweeps", "write"), True)),
    )
    for name, value in rows:
        print(f"{name:36s} {value(cpu):9.3f} {value(wall):9.3f}")
    ratio = cpu.baseline / cpu.ours(ours_stages)
    geometry = 1e3 * cpu.ours(GEOMETRY_STAGES, True)
    image = 1e3 * cpu.ours(IMAGE_STAGES, True) / cameras
    print(f"targets (CPU): ours >= 20x faster: {ratio:.1f}x -> {'met' if ratio >= 20 else 'MISSED'}; "
          f"projection + sweeps + write < 50 ms: {geometry:.1f} ms at {DEFAULT_UNIT_SAMPLES}-sample units -> "
          f"{'met' if geometry < 50 else 'MISSED'}; superpixels <= 45 ms an image (decoding incl.): {image:.1f} ms -> "
          f"{'met' if image <= 45 else 'MISSED'}")
    print(f"(projection + sweeps + write = {' + '.join(GEOMETRY_STAGES)}; the features stage has no baseline "
          "counterpart: SLidR runs its teacher in the training loop)")


def print_quality(base: dict[str, float], ours: dict[str, float], images: int) -> None:
    print(f"\nsuperpixel quality, mean over {images} images (higher is better; class = raw-class maps, "
          "object = class x object id)")
    print(f"{'method':22s} {'BR@2 class':>11s} {'ASA class':>10s} {'BR@2 obj':>9s} {'ASA obj':>8s}")
    for name, q in (("skimage SLIC (SLidR)", base), ("ours (slic_fast)", ours)):
        print(f"{name:22s} {q['br_class']:11.4f} {q['asa_class']:10.4f} {q['br_object']:9.4f} {q['asa_object']:8.4f}")
    better = ours["br_class"] >= base["br_class"] and ours["asa_class"] >= base["asa_class"]
    print(f"ours - baseline on class maps: BR {ours['br_class'] - base['br_class']:+.4f}, "
          f"ASA {ours['asa_class'] - base['asa_class']:+.4f} -> {'equal or better' if better else 'WORSE'}")


def print_projection(cpu: Figures, cores: int) -> None:
    print(f"\nprojected for the full nuScenes ({NUSCENES_KEYFRAMES:,} keyframes, {NUSCENES_IMAGES:,} images) from the "
          f"CPU figures, {DEFAULT_UNIT_SAMPLES}-sample units, perfect scaling over cores")
    geometry = GEOMETRY_STAGES
    rows = (("baseline (SLidR)", cpu.baseline),
            ("ours w/o features", cpu.ours(IMAGE_STAGES + geometry, True)),
            ("  superpixels", cpu.ours(IMAGE_STAGES, True)),
            ("  projection..write", cpu.ours(geometry, True)),
            ("ours features (demo)", cpu.ours(TEACHER_STAGES, True)),
            ("ours all stages", cpu.ours(IMAGE_STAGES + geometry + TEACHER_STAGES, True)))
    print(f"{'':22s} {'1 core':>10s} {f'{cores} cores':>10s}")
    for name, per_sample in rows:
        seconds = per_sample * NUSCENES_KEYFRAMES
        print(f"{name:22s} {_duration(seconds):>10s} {_duration(seconds / cores):>10s}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=4, help="keyframes in the world (one scene)")
    parser.add_argument("--image-size", default="1600x900", help="camera WIDTHxHEIGHT")
    parser.add_argument("--source", choices=("synth", "photos"), default="synth",
                        help="camera images: the synthetic world's renders, or six photographs (photo_world.py)")
    parser.add_argument("--world", type=Path, default=None,
                        help="world cache folder (default /tmp/superflow_bench_world, or ..._photo_world)")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes of the pipeline (median per stage)")
    parser.add_argument("--cores", type=int, default=16, help="N for the N-core projection")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    cv2.setNumThreads(1)
    import torch

    torch.set_num_threads(1)
    width, height = parse_image_size(args.image_size)
    if args.source == "photos":
        # Imported here, not at the top: bench_memory.py imports this module and measures its imports.
        sys.path.insert(0, str(Path(__file__).resolve().parent))  # photo_world.py sits beside this script
        from photo_world import PHOTOS, ensure_photo_world

        folder = args.world or Path("/tmp/superflow_bench_photo_world")
        world = ensure_photo_world(folder, lambda p: ensure_world(p, args.samples, width, height), width, height)
        print(f"camera images: the photographs {', '.join(PHOTOS)}", flush=True)
    else:
        world = ensure_world(args.world or Path("/tmp/superflow_bench_world"), args.samples, width, height)
    config = open_run_dataset(pipeline_config(world, args.samples))[0]
    channels = tuple(config.dataset.cameras)
    reader = NuScenesReader(world, VERSION, n_sweeps=config.sweeps.num_sweeps)
    tables = load_tables(world, VERSION)
    tokens = reader.scenes()[0].sample_tokens[: args.samples]
    print(f"world {world}: {len(tokens)} keyframes x {len(channels)} cameras at {width}x{height}; one thread; "
          f"{os.cpu_count()} cores on this machine (shared)", flush=True)

    scratch = Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    try:
        # The engine end to end once: a check that the harness below times what a run does, and the
        # warm-up (imports, teacher build, OpenCV tables are not per-sample costs).
        started = time.perf_counter()
        options = RunOptions(scheduler="sync", progress=False, limit=len(tokens))
        summary = run_preprocess(config, scratch / "engine", options).summary
        engine_wall = time.perf_counter() - started
        baseline: list[BaselineSample] = []
        runs: list[StageTimes] = []  # one unit of all samples
        aparts: list[StageTimes] = []  # one unit per sample, for the fixed cost per unit
        single = replace(config, units=UnitsConfig(max_samples=1))
        for i, token in enumerate(tokens):  # interleaved, so load changes on the shared machine hit both
            baseline.append(slidr_sample(tables, reader, token, channels))
            last = baseline[-1]
            print(f"  baseline sample {i}: {last.total(1):.2f} s CPU, {last.total(0):.2f} s wall", flush=True)
            if i < args.repeats:
                runs.append(time_stages(config, scratch / f"run{i}", len(tokens)))
                aparts.append(time_stages(single, scratch / f"apart{i}", len(tokens)))
                cpu_s = sum(runs[-1].per_sample(s, 1) for s in runs[-1].seconds)
                print(f"  pipeline pass {i}: {cpu_s:.2f} s/sample CPU", flush=True)
        while len(runs) < args.repeats:
            runs.append(time_stages(config, scratch / f"run{len(runs)}", len(tokens)))
            aparts.append(time_stages(single, scratch / f"apart{len(aparts)}", len(tokens)))
        measure = quality if args.source == "synth" else (lambda _, *rest: photo_quality(*rest))
        q_ours = measure(world, reader, stored_superpixels(scratch / "run0", config, len(tokens)), channels)
        q_base = measure(world, reader, {t: b.segments for t, b in zip(tokens, baseline)}, channels)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    ours, apart = median_times(runs), median_times(aparts)
    cpu, wall = figures(baseline, ours, apart, 1), figures(baseline, ours, apart, 0)
    engine_stages = sum(s.compute_s for s in summary.stages) / ours.samples
    print(f"\nrun_preprocess (sync, engine) once: {engine_stages:.3f} s/sample summed over its stage tasks, "
          f"{engine_wall / ours.samples:.3f} s/sample wall with planning, manifest and frames (wall clock, first run)")
    print_stages(ours, cpu, wall)
    print_headline(cpu, wall, len(channels))
    if args.source == "synth":
        print_quality(q_base, q_ours, len(channels) * len(tokens))
    else:
        print_photo_quality(q_base, q_ours, len(channels) * len(tokens))
    print_projection(cpu, args.cores)
    return 0


if __name__ == "__main__":
    sys.exit(main())
