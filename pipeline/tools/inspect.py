"""`describe_output`: what a shard folder holds, in words, and one sample in detail (optionally a PNG).

The summary reads frames.parquet and the small per-superpixel arrays of each shard, never the point
arrays, so it stays quick on a full nuScenes output. The PNG needs more than the shards hold: the camera
images come from the dataset named in `OUT/config.yaml` and the superpixel maps from the stage store
under `OUT/work` (`superpixels` stage), which is why it is optional.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry, adapter_entry, open_adapter
from superflow.pipeline.base.errors import MissingRecordError
from superflow.pipeline.run.settings import PipelineConfig
from superflow.pipeline.teachers.demo import DEMO_TEACHER_NAME
from superflow.pipeline.tools.visualize import CameraView, sample_mosaic, write_png
from superflow.pipeline.superpixels.onnx_sidecar import read_sidecar, sidecar_path
from superflow.pipeline.tools.inspect_scans import scan_details, scans_summary
from superflow.schemas import (FRAMES, QUARANTINED_PREFIX, SCANS_DIR, SHARD, SHARD_DIR, STATUS_OK, open_group, read_rows,
                               read_table, sample_slice)
from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ArtifactNotFoundError, SuperFlowError
from superflow.schemas.layout import require_output_folder

logger = logging.getLogger(__name__)

WORK_DIR = "work"  # as in superflow.pipeline.run.preprocess (not imported: inspecting must not pull in the runner)
CONFIG_FILE = "config.yaml"
MAX_REASONS = 5
ONNX_BACKEND = "onnx"


def describe_output(out: str | Path, *, sample: str | None = None, png_dir: str | Path | None = None,
                    adapters: Sequence[AdapterEntry] = ADAPTERS) -> str:
    """A plain-text summary of the output folder `out` and of one sample.

    Args:
        out: the folder `superflow-pipeline run --out` wrote.
        sample: the sample token to show; default the first ok sample.
        png_dir: when given, also write `<png_dir>/<token>.png` (see `superflow.pipeline.tools.visualize`).
        adapters: the datasets config.yaml's `dataset.name` may name (the PNG reads the images).

    Raises:
        ArtifactNotFoundError: `out` is not an output folder, or frames.parquet (or, for the PNG,
            config.yaml) is missing.
        SchemaVersionError: an artifact has another schema version (the message names the stage).
        MissingRecordError: `sample` is not in frames.parquet.
    """
    out = Path(out)
    require_output_folder(out)
    rows = read_table(out / FRAMES.path, FRAMES).to_pylist()
    ok_rows = [r for r in rows if r["status"] == STATUS_OK]
    scans = _is_scans_folder(out, rows)
    if scans:
        layout_lines, groups = scans_summary(out, ok_rows)
        lines = _status_lines(out, rows, ok_rows) + layout_lines + [f"on disk: {_disk_usage(out, SCANS_DIR)}"]
    else:
        groups = {rel: open_group(out / rel, SHARD) for rel in sorted({r["shard"] for r in ok_rows})}
        lines = _status_lines(out, rows, ok_rows) + _summary(out, rows, ok_rows, groups)
    row = _pick(rows, ok_rows, sample, out)
    lines.append("")
    if row["status"] != STATUS_OK:
        lines += [f"sample {row['sample_token']} (scene {row['scene_name']}): {row['status']}",
                  "  no shard data for a quarantined sample"]
        if png_dir is not None:
            lines.append("png: not written (the sample is quarantined)")
        return "\n".join(lines)
    group = groups[row["shard"]]
    if scans:
        lines += scan_details(row, group)
        if png_dir is not None:
            lines.append("png: not written (a scans folder holds no camera images or superpixels to draw)")
        return "\n".join(lines)
    lines += _sample_details(row, group)
    if png_dir is not None:
        lines.append(f"png: {write_sample_png(out, row, group, Path(png_dir), adapters)}")
    return "\n".join(lines)


def _is_scans_folder(out: Path, rows: Sequence[dict[str, Any]]) -> bool:
    """Whether `out` is the scans layout: its frames point into scans/ (or, with no rows, only scans/ exists)."""
    shards = {str(r["shard"]).split("/")[0] for r in rows if r["shard"]}
    if shards:
        return shards == {SCANS_DIR}
    return (out / SCANS_DIR).is_dir() and not (out / SHARD_DIR).is_dir()


def _status_lines(out: Path, rows: Sequence[dict[str, Any]], ok_rows: Sequence[dict[str, Any]]) -> list[str]:
    quarantined = [r for r in rows if r["status"].startswith(QUARANTINED_PREFIX)]
    lines = [
        f"output: {out}",
        f"samples: {len(ok_rows)} ok, {len(quarantined)} quarantined (of {len(rows)})",
    ]
    for r in quarantined[:MAX_REASONS]:
        lines.append(f"  quarantined {r['sample_token']}: {r['status'][len(QUARANTINED_PREFIX):]}")
    if len(quarantined) > MAX_REASONS:
        lines.append(f"  ... and {len(quarantined) - MAX_REASONS} more (see manifest.parquet)")
    return lines


def _summary(out: Path, rows: Sequence[dict[str, Any]], ok_rows: Sequence[dict[str, Any]],
             groups: dict[str, Any]) -> list[str]:
    teachers = sorted({r["teacher"] for r in ok_rows})
    backends = sorted({r["superpixel_backend"] for r in ok_rows})
    dims = sorted({int(g.attrs["feature_dim"]) for g in groups.values()})
    lines = [
        f"shards: {len(groups)}",
        f"scenes: {len({r['scene_name'] for r in rows})}",
        f"superpixel backend: {', '.join(backends) or '-'}",
        f"teacher: {', '.join(teachers) or '-'}",
    ]
    if ONNX_BACKEND in backends:
        lines += onnx_model_lines(out / CONFIG_FILE)
    if DEMO_TEACHER_NAME in teachers:
        lines.append(f"  !!! WARNING: the teacher is {DEMO_TEACHER_NAME}, a RANDOM-INIT network: its features carry no "
                     "learned knowledge and are for plumbing tests only; set features.teacher.name and "
                     "features.teacher.checkpoint (dinov2_vitb14, resnet50, ...) for real pretraining !!!")
    lines.append(f"feature dim: {', '.join(map(str, dims)) or '-'}")
    if ok_rows:
        mean = {c: float(np.mean([r[c] for r in ok_rows])) for c in ("num_points", "num_dense_points", "num_superpixels")}
        lines.append(f"per sample (mean): points {mean['num_points']:.1f}, dense points {mean['num_dense_points']:.1f}, "
                     f"superpixels {mean['num_superpixels']:.1f}")
        # point_count is the bincount of points/superpoint, so its sum is the points with a superpoint,
        # without reading the point arrays.
        with_superpoint = sum(int(np.asarray(_rows(g, "superpixels/point_count"), dtype=np.int64).sum()) for g in groups.values())
        total = sum(r["num_points"] for r in ok_rows)
        lines.append(f"points with a superpoint: {100.0 * with_superpoint / max(total, 1):.1f}%")
    lines.append(f"on disk: {_disk_usage(out, SHARD_DIR)}")
    return lines


def onnx_model_lines(config_path: Path) -> list[str]:
    """The superpixel model a run's config names, and a warning when its sidecar says random weights."""
    if not config_path.is_file():
        return [f"  superpixel model: unknown ({config_path} is missing)"]
    onnx = resolve_config(PipelineConfig, config_path).superpixels.onnx
    if onnx is None:
        return []
    side_path = sidecar_path(onnx.model_path)
    if not side_path.is_file():
        return [f"  superpixel model: {onnx.model_path} (no sidecar {side_path}: its weights' origin is unknown)"]
    try:
        sidecar = read_sidecar(side_path)
    except SuperFlowError as error:
        return [f"  superpixel model: {onnx.model_path} (its sidecar is unreadable: {error})"]
    source = sidecar.source
    lines = [f"  superpixel model: {onnx.model_path} ({sidecar.arch} {source.get('model_id', '?')}, "
             f"weights {source.get('weights', '?')})"]
    if sidecar.random_init:
        lines.append(f"  !!! WARNING: the superpixel model is RANDOM-INIT (seed {source.get('seed', '?')}): its "
                     "classes carry no learned knowledge and are for plumbing tests only; export a trained model "
                     "with superflow-pipeline export-vfm --weights FOLDER_OR_HUB_ID for real pretraining !!!")
    return lines


def _disk_usage(out: Path, data_dir: str) -> str:
    def size(path: Path) -> int:
        if path.is_file():
            return path.stat().st_size
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else 0

    data = size(out / data_dir)
    tables = size(out / FRAMES.path) + size(out / "manifest.parquet")
    work = size(out / WORK_DIR)
    return (f"{data_dir} {_mib(data)}, frames+manifest {_mib(tables)} (the training contract); "
            f"work folder {_mib(work)} (the run's records, which make re-runs resume, and any stage outputs "
            "kept with --keep-intermediates: superflow-pipeline clean-work releases those)")


def _mib(n: int) -> str:
    return f"{n / 2**20:.2f} MiB"


def _pick(rows: Sequence[dict[str, Any]], ok_rows: Sequence[dict[str, Any]], sample: str | None,
          out: Path) -> dict[str, Any]:
    if sample is None:
        if ok_rows:
            return ok_rows[0]
        if rows:
            return rows[0]
        raise MissingRecordError(f"{out / FRAMES.path} has no rows; re-run superflow-pipeline run --out {out}")
    for row in rows:
        if row["sample_token"] == sample:
            return row
    examples = ", ".join(r["sample_token"] for r in rows[:3])
    raise MissingRecordError(f"sample {sample!r} is not in {out / FRAMES.path}; pick one of its tokens, e.g. {examples}")


def _sample_details(row: dict[str, Any], group: Any) -> list[str]:
    i = int(row["index_in_shard"])
    channels = list(group.attrs["camera_channels"])
    pairs = sample_slice(_rows(group, "pairs/offsets"), i)
    cams = np.asarray(_rows(group, "pairs/camera", pairs), dtype=np.int64)
    sp = sample_slice(_rows(group, "superpixels/offsets"), i)
    sp_camera = np.asarray(_rows(group, "superpixels/camera", sp), dtype=np.int64)
    sp_points = np.asarray(_rows(group, "superpixels/point_count", sp), dtype=np.int64)
    time = datetime.fromtimestamp(row["timestamp_us"] / 1e6, tz=timezone.utc).isoformat(timespec="milliseconds")
    pair_counts = np.bincount(cams, minlength=len(channels))
    lines = [
        f"sample: {row['sample_token']} ({row['shard']} index {i})",
        f"  scene: {row['scene_name']} ({row['scene_token']})",
        f"  time: {row['timestamp_us']} us ({time})",
        f"  neighbours: prev {row['prev_sample_token'] or '-'}, next {row['next_sample_token'] or '-'}",
        f"  points {row['num_points']}, dense points {row['num_dense_points']}, superpixels {row['num_superpixels']} "
        f"({int(np.count_nonzero(sp_points))} with points)",
        "  pairs per camera: " + ", ".join(f"{c} {int(n)}" for c, n in zip(channels, pair_counts)),
    ]
    per_camera = []
    for c, name in [(-1, "shared")] + list(enumerate(channels)):
        mine = sp_camera == c
        if np.any(mine):
            per_camera.append(f"{name} {int(np.count_nonzero(sp_points[mine]))}/{int(np.count_nonzero(mine))}")
    lines.append("  superpixels with points / all, per camera: " + ", ".join(per_camera))
    return lines


def write_sample_png(out: Path, row: dict[str, Any], group: Any, png_dir: Path,
                     adapters: Sequence[AdapterEntry] = ADAPTERS) -> Path:
    """Draw one ok sample (images from the dataset, maps from the stage store, points from the shard)."""
    config_path = out / CONFIG_FILE
    if not config_path.is_file():
        raise ArtifactNotFoundError(f"{config_path} is missing, so the dataset of {out} is unknown; re-run "
                                    f"superflow-pipeline run --out {out} (it writes the resolved config)")
    config = resolve_config(PipelineConfig, config_path)
    ds = config.dataset
    token = row["sample_token"]
    adapter = open_adapter(adapter_entry(ds.name, adapters), ds.dataroot, ds.version,
                           num_sweeps=config.sweeps.num_sweeps, scenes=ds.scenes, split=ds.split,
                           label_config=ds.label_config, waymo=ds.waymo)
    record = adapter.record(token)
    by_channel = {c.channel: c for c in record.cameras}
    segments = _superpixel_maps(out, token)
    i = int(row["index_in_shard"])
    pairs = sample_slice(_rows(group, "pairs/offsets"), i)
    points = sample_slice(_rows(group, "points/offsets"), i)
    point_index = np.asarray(_rows(group, "pairs/point_index", pairs), dtype=np.int64)
    camera = np.asarray(_rows(group, "pairs/camera", pairs), dtype=np.int64)
    uv = np.asarray(_rows(group, "pairs/uv", pairs))
    superpoint = np.asarray(_rows(group, "points/superpoint", points), dtype=np.int64)[point_index]
    views = []
    for c, channel in enumerate(ds.cameras):
        mine = camera == c
        views.append(CameraView(channel=channel, image_rgb=adapter.image(by_channel[channel]),
                                segments=segments[c] if segments is not None else None,
                                uv=uv[mine], superpoint=superpoint[mine]))
    title = f"{token}  {row['scene_name']}  t={row['timestamp_us']} us  superpixels {row['num_superpixels']}"
    if segments is None:
        title += "  (no superpixel maps in the work folder: boundaries not drawn; see the log)"
    return write_png(png_dir / f"{token}.png", sample_mosaic(views, title=title))


def _superpixel_maps(out: Path, token: str) -> list[np.ndarray] | None:
    """The sample's per-camera superpixel maps from the `superpixels` stage store, or None (logged)."""
    from superflow.pipeline.run.graph import STORED_TYPES  # the stage modules, only when maps are drawn

    store = ArtifactStore(out / WORK_DIR, types=STORED_TYPES)
    folder = store.stage_dir("superpixels")
    for sidecar_path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
        sidecar = store.read_sidecar("superpixels", sidecar_path.stem)
        if sidecar is None or token not in sidecar.samples or not sidecar.has_data:
            continue
        try:
            stored = store.read_outputs("superpixels", sidecar.unit)["superpixels"]
        except SuperFlowError as err:
            logger.warning("cannot read the superpixel maps of %s: %s", token, err)
            return None
        if token in stored:
            return [r.segments for r in stored[token].results]
    logger.warning("no superpixel maps of sample %s under %s (runs release them once the shard is written); the PNG "
                   "shows points only. To draw the boundaries, run the same command with --stage superpixels "
                   "--force (or with --keep-intermediates), which keeps them", token, folder)
    return None


def _rows(group: Any, key: str, rows: slice = slice(None)) -> np.ndarray:
    """`group[key][rows]`; a chunk that fails its checksum is one CorruptChunkError naming the shard."""
    return read_rows(group[key], key, SHARD, str(getattr(group.store, "root", group.store)), rows)
