"""Write labelled scans (`superflow.scans` groups + `frames.parquet`) for downstream training/evaluation.

Output layout (docs/SHARDS.md):
    OUT/frames.parquet            superflow.frames, one row per scan (num_dense_points = num_superpixels
                                  = 0, superpixel_backend = teacher = "")
    OUT/scans/scan-NNNNN.zarr     superflow.scans groups of at most `max_scans_per_shard` scans
    OUT/config.yaml               the resolved `ScansConfig`

Both datasets feed the same path: an adapter (`SemanticKittiReader`, `NuScenesReader`) becomes a
`ScanSource` of scenes (SemanticKITTI sequences, nuScenes scenes), each a time-ordered tuple of
`ScanRef`s. Whole scenes are packed into groups; a scene longer than the cap is cut into near-equal
time-ordered chunks. As in the training output, prev/next tokens are the adjacent scans of the same scene
in the same group (`superflow-pipeline validate` checks that), so links are lost only where a long scene
is cut.

Failure policy: strict. A bad file stops the run with the adapter's error naming it: an evaluation set
that silently lost scans would report another benchmark's mIoU. Every group and the frame table are
written atomically; frames.parquet is written last, so it only ever lists complete groups.
"""

from __future__ import annotations

import logging
import math
import re
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import numpy as np

from superflow.pipeline.datasets.nuscenes import NuScenesReader, read_lidarseg, read_points
from superflow.pipeline.datasets.semantickitti import SemanticKittiReader
from superflow.pipeline.errors import DataFileError, DatasetError
from superflow.schemas import FRAMES, STATUS_OK, write_group, write_table
from superflow.schemas.config import save_resolved_config
from superflow.schemas.errors import ConfigError
from superflow.schemas.scans import SCANS, SCANS_DIR, scans_relpath

logger = logging.getLogger(__name__)

DatasetKind = Literal["nuscenes", "semantickitti"]
NUSCENES_DEFAULT_VERSION = "v1.0-trainval"
CONFIG_FILE = "config.yaml"
_GROUP_NAME = re.compile(r"^scan-\d{5}\.zarr$")


@dataclass(frozen=True)
class ScansConfig:
    """The settings of one `write_scans` run, saved as OUT/config.yaml."""

    dataset: str = "semantickitti"
    dataroot: str = ""
    version: str | None = None
    split: str | None = None
    max_scans_per_shard: int = 200


@dataclass(frozen=True)
class ScanRef:
    """One scan before loading: `global_from_lidar` (4, 4) float64 global <- LiDAR at `timestamp_us`."""

    token: str
    scene_token: str
    scene_name: str
    timestamp_us: int
    global_from_lidar: np.ndarray
    points_path: Path
    label_path: Path | None


@dataclass(frozen=True)
class ScanArrays:
    """One loaded scan: xyz (n, 3) float32 LiDAR frame, intensity (n,) float32, ring (n,) uint8,
    label (n,) uint8 learning classes (0 = ignore)."""

    xyz: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    label: np.ndarray


class ScanSource(Protocol):
    """A dataset seen as scenes of labelled scans."""

    dataset: str
    class_names: tuple[str, ...]

    def scenes(self) -> list[tuple[ScanRef, ...]]:
        """Every selected scene as its time-ordered scans."""
        ...

    def load(self, ref: ScanRef) -> ScanArrays:
        """The points and labels of one scan."""
        ...


class KittiSource:
    """SemanticKITTI sequences (all present ones, or those of the official `split`)."""

    def __init__(self, dataroot: Path, version: str | None, split: str | None) -> None:
        if version is not None:
            raise ConfigError(f"SemanticKITTI has no versions; drop --version (got {version!r})")
        self.reader = SemanticKittiReader(dataroot)
        self.split = split
        self.dataset = self.reader.dataset
        self.class_names = self.reader.class_names

    def scenes(self) -> list[tuple[ScanRef, ...]]:
        """One scene per sequence, scans in index order."""
        out = []
        for sequence in self.reader.sequences(self.split):
            out.append(tuple(
                ScanRef(token=s.token, scene_token=s.sequence, scene_name=s.sequence, timestamp_us=s.timestamp_us,
                        global_from_lidar=s.global_from_lidar, points_path=s.velodyne_path, label_path=s.label_path)
                for s in self.reader.scans(sequence)
            ))
        return out

    def load(self, ref: ScanRef) -> ScanArrays:
        """Ring 0: a velodyne .bin carries no beam index."""
        points = self.reader.read_scan(ref.points_path)
        n = points.shape[0]
        label = (np.zeros(n, dtype=np.uint8) if ref.label_path is None
                 else self.reader.read_labels(ref.label_path, n))
        return ScanArrays(xyz=np.ascontiguousarray(points[:, :3]), intensity=np.ascontiguousarray(points[:, 3]),
                          ring=np.zeros(n, dtype=np.uint8), label=label)


class NuScenesSource:
    """nuScenes keyframes with lidarseg labels (16 classes), every scene of the version."""

    def __init__(self, dataroot: Path, version: str | None, split: str | None) -> None:
        if split is not None:
            raise ConfigError(
                f"nuScenes split {split!r}: the official scene lists are not bundled; write a version folder "
                "that holds only the split's scenes, or leave --split out"
            )
        self.version = version or NUSCENES_DEFAULT_VERSION
        self.reader = NuScenesReader(dataroot, self.version)
        self.dataset = f"nuscenes/{self.version}"
        self.class_names = tuple(self.reader.class_names[1:])  # entry 0 of the reader's names is "ignore"

    def scenes(self) -> list[tuple[ScanRef, ...]]:
        """One scene per nuScenes scene, keyframes in time order."""
        out = []
        for scene in self.reader.scenes():
            records = [self.reader.keyframe(token) for token in scene.sample_tokens]
            out.append(tuple(
                ScanRef(token=r.sample_token, scene_token=r.scene_token, scene_name=r.scene_name,
                        timestamp_us=r.timestamp_us, global_from_lidar=r.global_from_lidar,
                        points_path=r.lidar_path, label_path=r.lidarseg_path)
                for r in records
            ))
        return out

    def load(self, ref: ScanRef) -> ScanArrays:
        """Keyframe points without labels (no lidarseg record) get label 0 everywhere."""
        cloud = read_points(ref.points_path)
        n = cloud.shape[0]
        if ref.label_path is None:
            label = np.zeros(n, dtype=np.uint8)
        else:
            label = self.reader.labels16(read_lidarseg(ref.label_path, n))
        ring = cloud[:, 4]
        if np.any((ring < 0) | (ring > 255)):
            raise DataFileError(f"LiDAR file {ref.points_path} holds ring indices outside 0..255; it is corrupt")
        return ScanArrays(xyz=np.ascontiguousarray(cloud[:, :3]), intensity=np.ascontiguousarray(cloud[:, 3]),
                          ring=ring.astype(np.uint8), label=label.astype(np.uint8))


SOURCES: dict[str, type[KittiSource] | type[NuScenesSource]] = {
    "nuscenes": NuScenesSource,
    "semantickitti": KittiSource,
}


def make_source(reader_kind: str, dataroot: Path, *, version: str | None, split: str | None) -> ScanSource:
    """The `ScanSource` of a dataset kind; ConfigError listing the known kinds otherwise."""
    if reader_kind not in SOURCES:
        raise ConfigError(f"unknown dataset {reader_kind!r} for scans; known: {sorted(SOURCES)}")
    return SOURCES[reader_kind](dataroot, version, split)


Chunk = tuple[int, int, int]  # (scene index, first scan, one past the last scan)


def plan_shards(scene_lengths: Sequence[int], max_scans: int) -> list[list[Chunk]]:
    """Pack scenes into groups of at most `max_scans` scans, in order.

    A scene longer than `max_scans` is cut into ceil(L / max_scans) chunks of near-equal length (so no
    tiny tail chunk); chunks are packed greedily, a new group starting when the next chunk would not fit.
    Returns the groups, each a list of (scene, start, stop) chunks.
    """
    if max_scans < 1:
        raise ConfigError(f"max_scans_per_shard must be >= 1, got {max_scans}")
    shards: list[list[Chunk]] = []
    current: list[Chunk] = []
    filled = 0
    for scene, length in enumerate(scene_lengths):
        pieces = max(1, math.ceil(length / max_scans))
        bounds = [round(k * length / pieces) for k in range(pieces + 1)]
        for start, stop in zip(bounds[:-1], bounds[1:]):
            if stop == start:
                continue
            if current and filled + (stop - start) > max_scans:
                shards.append(current)
                current, filled = [], 0
            current.append((scene, start, stop))
            filled += stop - start
    if current:
        shards.append(current)
    return shards


def scans_arrays(scans: Sequence[ScanArrays], refs: Sequence[ScanRef]) -> dict[str, np.ndarray]:
    """The arrays of one scans group ("subgroup/name" -> array) for `scans`, in that order."""
    offsets = np.zeros(len(scans) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(s.xyz) for s in scans])
    return {
        "points/xyz": np.concatenate([s.xyz for s in scans]).astype(np.float32, copy=False).reshape(-1, 3),
        "points/intensity": np.concatenate([s.intensity for s in scans]).astype(np.float32, copy=False),
        "points/ring": np.concatenate([s.ring for s in scans]).astype(np.uint8, copy=False),
        "points/label": np.concatenate([s.label for s in scans]).astype(np.uint8, copy=False),
        "points/offsets": offsets,
        "calib/global_from_lidar": np.stack([r.global_from_lidar for r in refs]).astype(np.float64),
        "calib/timestamp_us": np.array([r.timestamp_us for r in refs], dtype=np.int64),
    }


def frame_rows(refs: Sequence[ScanRef], counts: Sequence[int], *, dataset: str, shard: str) -> dict[str, list]:
    """The FRAMES columns of one group's scans; prev/next link scans of one scene within the group."""
    rows: dict[str, list] = {c.name: [] for c in FRAMES.columns}
    for i, (ref, count) in enumerate(zip(refs, counts)):
        prev = refs[i - 1] if i > 0 else None
        nxt = refs[i + 1] if i + 1 < len(refs) else None
        values = {
            "sample_token": ref.token, "scene_token": ref.scene_token, "scene_name": ref.scene_name,
            "dataset": dataset, "timestamp_us": ref.timestamp_us, "shard": shard, "index_in_shard": i,
            "prev_sample_token": prev.token if prev is not None and prev.scene_token == ref.scene_token else None,
            "next_sample_token": nxt.token if nxt is not None and nxt.scene_token == ref.scene_token else None,
            "num_points": int(count), "num_dense_points": 0, "num_superpixels": 0,
            "global_from_lidar": np.asarray(ref.global_from_lidar, dtype=np.float64).reshape(16).tolist(),
            "superpixel_backend": "", "teacher": "", "status": STATUS_OK,
        }
        for name, value in values.items():
            rows[name].append(value)
    return rows


def write_scans(
    reader_kind: DatasetKind,
    dataroot: Path | str,
    out: Path | str,
    *,
    version: str | None = None,
    split: str | None = None,
    max_scans_per_shard: int = 200,
) -> Path:
    """Write every selected scan of a dataset as `superflow.scans` groups plus frames.parquet under `out`.

    Args:
        reader_kind: "semantickitti" (root holding `sequences/` or `dataset/sequences/`) or "nuscenes".
        dataroot: the dataset root.
        out: the output folder (created; groups of an earlier run beyond the new count are removed).
        version: nuScenes table folder (default v1.0-trainval); must be None for SemanticKITTI.
        split: SemanticKITTI official split "train" | "valid" | "test" (None: every sequence present).
        max_scans_per_shard: the cap on scans per group.

    Returns:
        `out`.

    Raises:
        ConfigError: unknown dataset kind or split, a version for SemanticKITTI, a split for nuScenes.
        DatasetError: nothing to write, or a malformed dataset (the adapter's errors, naming the file).
    """
    out = Path(out)
    source = make_source(reader_kind, Path(dataroot), version=version, split=split)
    resolved_version = (version or NUSCENES_DEFAULT_VERSION) if reader_kind == "nuscenes" else version
    config = ScansConfig(dataset=reader_kind, dataroot=str(Path(dataroot).absolute()), version=resolved_version,
                         split=split, max_scans_per_shard=max_scans_per_shard)
    scenes = source.scenes()
    plan = plan_shards([len(s) for s in scenes], max_scans_per_shard)
    if not plan:
        raise DatasetError(f"{dataroot}: no scans to write for dataset {reader_kind!r} and split {split!r}")
    columns: dict[str, list] = {c.name: [] for c in FRAMES.columns}
    for index, chunks in enumerate(plan):
        refs = [scenes[scene][j] for scene, start, stop in chunks for j in range(start, stop)]
        rel = scans_relpath(index)
        for name, values in _write_group(source, refs, out / rel, rel).items():
            columns[name].extend(values)
    write_table(out / FRAMES.path, FRAMES, columns)
    save_resolved_config(config, out / CONFIG_FILE)
    _remove_stale_groups(out, len(plan))
    logger.info("wrote %d scans of %s in %d group(s) under %s", len(columns["sample_token"]), source.dataset,
                len(plan), out)
    return out


def _write_group(source: ScanSource, refs: Sequence[ScanRef], path: Path, rel: str) -> dict[str, list]:
    scans = [source.load(ref) for ref in refs]
    num_classes = len(source.class_names)
    for ref, scan in zip(refs, scans):
        if scan.label.size and int(scan.label.max()) > num_classes:
            raise DatasetError(f"scan {ref.token}: label {int(scan.label.max())} exceeds the {num_classes} classes")
    attrs = {"dataset": source.dataset, "sample_tokens": [r.token for r in refs],
             "class_names": list(source.class_names)}
    write_group(path, SCANS, scans_arrays(scans, refs), attrs)
    return frame_rows(refs, [len(s.xyz) for s in scans], dataset=source.dataset, shard=rel)


def _remove_stale_groups(out: Path, count: int) -> None:
    """Groups numbered beyond this run's count are left from an earlier, larger run: remove them."""
    folder = out / SCANS_DIR
    for path in sorted(folder.iterdir()):
        if _GROUP_NAME.match(path.name) and int(path.name[5:10]) >= count and path.is_dir():
            logger.info("removing %s, left by an earlier run", path)
            shutil.rmtree(path)
