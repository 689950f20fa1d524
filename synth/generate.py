"""Generate a synthetic world in the nuScenes v1.0 layout (tables, samples, sweeps, lidarseg, maps)
plus `superflow_gt/` ground truth; `generate_world` is the one entry point."""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from typing import Any

from superflow.synth import tables as tb
from superflow.synth.config import SynthConfig
from superflow.synth.ground_truth import gt_root
from superflow.synth.rig import BEAM_ELEVATIONS_DEG, build_rig, camera_ray_grid, lidar_ray_grid
from superflow.synth.scene_writer import RigRays, SceneSummary, write_scene
from superflow.synth.tokens import write_json_atomic
from superflow.schemas.errors import ConfigError

logger = logging.getLogger(__name__)

GENERATOR_VERSION = 1


@dataclass(frozen=True)
class WorldSummary:
    """What `generate_world` wrote: the dataroot, the version folder name, per-scene summaries, and the
    wall-clock and CPU seconds it took (the machine may be shared, so both are reported)."""

    dataroot: str
    version: str
    scenes: tuple[SceneSummary, ...]
    seconds: float
    cpu_seconds: float


def _settings(config: SynthConfig) -> dict[str, Any]:
    # The output folder and the skip flag do not change the world, and keeping them out keeps meta.json
    # byte-identical wherever the same seed is generated.
    return {k: v for k, v in dataclasses.asdict(config).items() if k not in ("out", "skip_existing")}


def _check_target(config: SynthConfig) -> None:
    """Refuse to mix two worlds in one folder (stale label files would break the devkit's lidarseg
    count check) and never overwrite a dataset this generator did not write."""
    meta = gt_root(config.out, config.version) / "meta.json"
    if meta.is_file():
        try:
            previous = json.loads(meta.read_text()).get("config")
        except json.JSONDecodeError:
            previous = None
        if previous != json.loads(json.dumps(_settings(config))):
            raise ConfigError(f"{config.out} already holds a synthetic {config.version} world made with other "
                              f"settings ({meta}); write to a fresh folder or delete the old one")
    elif (config.out / config.version / "scene.json").exists():
        raise ConfigError(f"{config.out / config.version} holds a nuScenes dataset that this generator did not "
                          "write; choose another --out")


def generate_world(config: SynthConfig) -> WorldSummary:
    """Write `config.scenes` scenes under `config.out`; the result loads with
    `NuScenes(config.version, config.out)`. Same config -> byte-identical files. Raises ConfigError if
    `config.out` holds another world or a dataset of another origin."""
    start, cpu_start = time.perf_counter(), time.process_time()
    _check_target(config)
    rig = build_rig(width=config.image_width, height=config.image_height, azimuth_steps=config.azimuth_steps,
                    max_range_m=config.lidar_max_range_m)
    rays = RigRays(lidar=lidar_ray_grid(rig.lidar), cameras=tuple(camera_ray_grid(c) for c in rig.cameras))
    tables = tb.empty_tables()
    tables["category"] = tb.category_records(config.seed)
    tables["attribute"] = tb.attribute_records(config.seed)
    tables["visibility"] = tb.visibility_records()
    tables["sensor"] = tb.sensor_records(config.seed, rig)
    summaries, tracks = [], []
    for index in range(config.scenes):
        summary, scene_tracks = write_scene(config, rig, rays, index, tables)
        summaries.append(summary)
        tracks.append(scene_tracks)
    (config.out / "lidarseg" / config.version).mkdir(parents=True, exist_ok=True)
    for name, records in tables.items():
        write_json_atomic(config.out / config.version / f"{name}.json", records)
    root = gt_root(config.out, config.version)
    write_json_atomic(root / "tracks.json", {"scenes": tracks})
    write_json_atomic(root / "meta.json", {
        "generator": "superflow.synth", "generator_version": GENERATOR_VERSION, "config": _settings(config),
        "lidar": {"beam_elevations_deg": [round(float(e), 4) for e in BEAM_ELEVATIONS_DEG],
                  "ring_order": "ring 0 is the lowest beam", "point_order": "azimuth column, then ring"},
        "conventions": {"raw_class": "nuScenes-lidarseg raw index 0..31, 0 = sky / no hit",
                        "instance": "object_id of tracks.json, 0 = ground or sky",
                        "depth": "uint16 camera z in metres * 256, 0 = no hit",
                        "pixel": "pixel (v, u) covers [u, u+1) x [v, v+1); rays go through pixel centres"},
    })
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    logger.info("synthetic world %s/%s: %d scenes in %.1f s (%.1f s CPU)", config.out, config.version, config.scenes,
                seconds, cpu_seconds)
    return WorldSummary(str(config.out), config.version, tuple(summaries), seconds, cpu_seconds)
