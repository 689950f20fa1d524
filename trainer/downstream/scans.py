"""The downstream reader: labelled scans out of a pipeline shard folder or a `superflow.scans` folder.

A `superflow.scans` group is a strict subset of the `superflow.shard` layout (`schemas/scans.py`):
both hold ``points/{xyz, intensity, ring, label, offsets}`` and ``calib/{global_from_lidar,
timestamp_us}`` under the same names, and both folders index their groups with ``frames.parquet``
(prev/next tokens name neighbours in the same group). So one reader serves both: the group's schema id
picks the spec it is validated against, and only the shared arrays are read.

Labels are the dataset's learning classes 1..C with 0 = ignore; C and the class names come from the
group attribute ``class_names`` (16 for nuScenes-lidarseg, 19 for SemanticKITTI).

Poses: a scans group says in attr ``poses`` whether ``calib/global_from_lidar`` is the dataset's pose
("dataset") or a stored identity ("none", a dataset without usable poses; `ScanIndex.has_poses` is
False and evaluation does not vote). Training shards always hold the dataset's poses: the shard layout
is written for camera datasets, whose calibration and sweeps need them.
"""

from __future__ import annotations

import logging
import os
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
import zarr
import zarr.errors
from numpy.typing import NDArray

from superflow.schemas import FRAMES, STATUS_OK, ArtifactNotFoundError, open_group, read_table, spec_by_id
from superflow.schemas.errors import SchemaError, SchemaVersionError
from superflow.schemas.scans import POSES_DATASET, SCANS
from superflow.schemas.spec import ZARR_ID_ATTR, ZARR_VERSION_ATTR, GroupSpec, check_identity
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

BUILD_HINT = (
    "make one with `superflow-pipeline run --out {root} ...` (training shards) or "
    "`superflow-pipeline scans --out {root} ...` (labelled scans)"
)
_COLUMNS = (
    "sample_token", "scene_name", "dataset", "timestamp_us", "shard", "index_in_shard",
    "prev_sample_token", "next_sample_token", "teacher", "superpixel_backend", "status",
)
_READABLE = ("superflow.shard", "superflow.scans")


@dataclass(frozen=True)
class ScanRef:
    """Where one labelled scan lives.

    Attributes:
        token: the scan's sample token.
        scene: its scene (sequence) name.
        group: the Zarr group path relative to the folder root.
        index: the scan's position in the group.
        timestamp_us: the scan's LiDAR timestamp.
        prev_token, next_token: the t-1 / t+1 scans of the same scene (None at a scene end or when the
            neighbour is not an ok scan of this folder).
    """

    token: str
    scene: str
    group: str
    index: int
    timestamp_us: int
    prev_token: str | None
    next_token: str | None


@dataclass(frozen=True)
class ScanIndex:
    """Every ok scan of a folder, in frames.parquet order, and what the folder says about its labels.

    Attributes:
        root: the folder.
        scans: the scans.
        class_names: names of label ids 1..C (attr ``class_names`` of the groups).
        dataset: the dataset name (frames.parquet ``dataset``).
        schema_id: ``superflow.shard`` or ``superflow.scans``.
        teacher, superpixel_backend: of a pipeline shard folder ("" for a scans folder).
        poses: "dataset" (the scans' ``global_from_lidar`` are poses) or "none" (attr ``poses`` of a
            scans folder written from a dataset without usable poses).
    """

    root: Path
    scans: tuple[ScanRef, ...]
    class_names: tuple[str, ...]
    dataset: str
    schema_id: str
    teacher: str
    superpixel_backend: str
    poses: str = POSES_DATASET

    @property
    def num_classes(self) -> int:
        """C, the number of real classes (label ids 1..C)."""
        return len(self.class_names)

    @property
    def has_poses(self) -> bool:
        """Whether each scan's ``global_from_lidar`` is a pose (temporal voting needs one)."""
        return self.poses == POSES_DATASET

    def scenes(self) -> list[str]:
        """Scene names in order of first appearance."""
        return list(dict.fromkeys(ref.scene for ref in self.scans))

    def by_token(self) -> dict[str, ScanRef]:
        """token -> ScanRef."""
        return {ref.token: ref for ref in self.scans}


@dataclass(frozen=True, eq=False)
class Scan:
    """One labelled scan.

    Attributes:
        token: sample token.
        xyz: (N, 3) float32 metres, the scan's LiDAR frame.
        intensity: (N,) float32 reflectance as stored.
        label: (N,) uint8 class id 1..C, 0 = ignore.
        global_from_lidar: (4, 4) float64, global <- LiDAR.
    """

    token: str
    xyz: NDArray[np.float32]
    intensity: NDArray[np.float32]
    label: NDArray[np.uint8]
    global_from_lidar: NDArray[np.float64]


def load_scan_index(data_dir: str | os.PathLike[str]) -> ScanIndex:
    """Index the ok scans of a shard or scans folder (reads frames.parquet and one group's attributes)."""
    root = Path(data_dir)
    path = root / FRAMES.path
    if not path.is_file():
        raise ArtifactNotFoundError(f"{path}: no frame index, so {root} holds no scans; " + BUILD_HINT.format(root=root))
    rows = [r for r in read_table(path, FRAMES, columns=_COLUMNS).to_pylist() if r["status"] == STATUS_OK]
    if not rows:
        raise TrainerError(f"{path}: no ok scan (every frame is quarantined, or none was written); " + BUILD_HINT.format(root=root))
    ok = {r["sample_token"] for r in rows}
    scans = tuple(
        ScanRef(
            token=r["sample_token"], scene=r["scene_name"], group=r["shard"], index=int(r["index_in_shard"]),
            timestamp_us=int(r["timestamp_us"]),
            prev_token=r["prev_sample_token"] if r["prev_sample_token"] in ok else None,
            next_token=r["next_sample_token"] if r["next_sample_token"] in ok else None,
        )
        for r in rows
    )
    spec, attrs = _group_spec(root / scans[0].group)
    index = ScanIndex(
        root=root, scans=scans, class_names=tuple(attrs["class_names"]), dataset=str(rows[0]["dataset"]),
        schema_id=spec.id, teacher=str(rows[0]["teacher"]), superpixel_backend=str(rows[0]["superpixel_backend"]),
        poses=_poses(root / scans[0].group, spec, attrs, root),
    )
    logger.info("indexed %s: %d scans in %d scenes (%s, %d classes, poses: %s)", root, len(scans),
                len(index.scenes()), spec.id, index.num_classes, index.poses)
    return index


def _poses(path: Path, spec: GroupSpec, attrs: dict[str, object], root: Path) -> str:
    """What a group says of its poses; a scans group of another version is refused with the re-run advice."""
    if spec.id != SCANS.id:
        return POSES_DATASET
    try:
        check_identity(attrs.get(ZARR_ID_ATTR), attrs.get(ZARR_VERSION_ATTR), SCANS, str(path))
    except SchemaVersionError as error:
        raise SchemaVersionError(f"{error}{rerun_command(root)}") from error
    return str(attrs["poses"])


def rerun_command(root: Path) -> str:
    """``; for this folder: <the run command>``, from the folder's config.yaml ("" when it cannot be read)."""
    try:
        dataset = yaml.safe_load((root / "config.yaml").read_text(encoding="utf-8"))["dataset"]
        name, dataroot, version = dataset["name"], dataset["dataroot"], dataset["version"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return ""
    words = ["--config", root / "config.yaml", "--dataset", name, "--dataroot", dataroot, "--version", version, "--out", root]
    return "; for this folder: superflow-pipeline run " + " ".join(shlex.quote(str(w)) for w in words) + \
        " --stage write --force"


def _group_spec(path: Path) -> tuple[GroupSpec, dict[str, object]]:
    """The spec a group declares itself as (shard or scans), and its attributes."""
    if not path.is_dir():
        raise ArtifactNotFoundError(f"{path}: group listed in frames.parquet is missing; rebuild the folder")
    try:
        attrs = zarr.open_group(path, mode="r", zarr_format=3).attrs.asdict()
    except (zarr.errors.GroupNotFoundError, FileNotFoundError) as exc:
        raise SchemaError(f"{path}: not a Zarr v3 group ({exc})") from exc
    schema_id = attrs.get(ZARR_ID_ATTR)
    if schema_id not in _READABLE:
        raise SchemaError(f"{path}: schema {schema_id!r} holds no labelled scans; readable: {list(_READABLE)}")
    spec = spec_by_id(str(schema_id))
    if not isinstance(spec, GroupSpec):
        raise SchemaError(f"{path}: {schema_id} is not a Zarr group spec")
    return spec, attrs


class ScanReader:
    """Reads scans by token; opens (and validates) each group once, on first use."""

    def __init__(self, index: ScanIndex) -> None:
        self.index = index
        self._refs = index.by_token()
        self._groups: dict[str, tuple[zarr.Group, NDArray[np.int64]]] = {}

    def ref(self, token: str) -> ScanRef:
        """The `ScanRef` of ``token``."""
        ref = self._refs.get(token)
        if ref is None:
            raise TrainerError(f"scan {token!r} is not an ok scan of {self.index.root}")
        return ref

    def read(self, token: str) -> Scan:
        """Scan ``token`` as numpy arrays."""
        ref = self.ref(token)
        group, offsets = self._open(ref.group)
        rows = slice(int(offsets[ref.index]), int(offsets[ref.index + 1]))
        return Scan(
            token=token,
            xyz=np.ascontiguousarray(group["points/xyz"][rows], dtype=np.float32),
            intensity=np.asarray(group["points/intensity"][rows], dtype=np.float32),
            label=np.asarray(group["points/label"][rows], dtype=np.uint8),
            global_from_lidar=np.asarray(group["calib/global_from_lidar"][ref.index], dtype=np.float64),
        )

    def _open(self, rel: str) -> tuple[zarr.Group, NDArray[np.int64]]:
        cached = self._groups.get(rel)
        if cached is not None:
            return cached
        path = self.index.root / rel
        spec, _ = _group_spec(path)
        try:
            group = open_group(path, spec)
        except SchemaVersionError as error:  # it names the stage to re-run; add this folder's command
            raise SchemaVersionError(f"{error}{rerun_command(self.index.root)}") from error
        names = tuple(group.attrs["class_names"])
        if names != self.index.class_names:
            raise TrainerError(
                f"{path}: class_names {list(names)} differ from the folder's first group "
                f"({list(self.index.class_names)}); one folder must hold one label set"
            )
        poses = _poses(path, spec, group.attrs.asdict(), self.index.root)
        if poses != self.index.poses:
            raise TrainerError(f"{path}: poses {poses!r} differ from the folder's first group ({self.index.poses!r}); "
                               "one folder must hold one dataset: rebuild it")
        tokens = list(group.attrs["sample_tokens"])
        for ref in self.index.scans:
            if ref.group == rel and (ref.index >= len(tokens) or tokens[ref.index] != ref.token):
                raise TrainerError(
                    f"{path}: frames.parquet puts scan {ref.token} at index {ref.index}, the group disagrees; "
                    "rebuild the folder"
                )
        self._groups[rel] = (group, np.asarray(group["points/offsets"][...], dtype=np.int64))
        logger.debug("opened %s (%s, %d scans)", path, spec.id, len(tokens))
        return self._groups[rel]
