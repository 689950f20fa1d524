"""Labelled scans for downstream training and evaluation: one camera-free Zarr v3 group per S scans.

A scans group is a strict subset of the training shard (`superflow.shards.SHARD`): the same `points/`
arrays minus `superpoint`, and the same `calib/` arrays minus the camera ones, with the same names,
dtypes, shapes, frames and offsets convention. So code that reads points, labels and poses out of a
training shard reads a scans group unchanged; only the schema id differs (pick the spec with
`superflow.schemas.catalog.spec_by_id(group.attrs["schema_id"])`).

The index beside the groups is the ordinary frame table (`superflow.index_tables.FRAMES`), one row per
scan, with num_dense_points = num_superpixels = 0 and superpixel_backend = teacher = "". As in the
training output, prev/next neighbours are scans of the same sequence/scene *in the same group*.

Labels are the dataset's own learning classes, 1..C with 0 = ignore; attr `class_names` names them,
so C is a property of the data (16 for nuScenes-lidarseg, 19 for SemanticKITTI), not of the spec.

Attr `poses` says whether `calib/global_from_lidar` is a pose: "dataset" (the dataset's own pose of
each scan, one frame per scene: temporal voting may use it) or "none" (the dataset has no usable
poses; the array holds the identity, which no reader may treat as a pose). Version 3 added it; a
version-2 group (no `poses`) is refused with the re-run advice.
"""

from __future__ import annotations

from superflow.schemas.spec import ArraySpec, AttrSpec, DimSpec, GroupSpec, SubgroupSpec

SCANS_DIR = "scans"
SCANS_PATTERN = SCANS_DIR + "/scan-{index:05d}.zarr"

_LIDAR = "LiDAR (the scan's own, at its timestamp)"

POSES_DATASET = "dataset"
POSES_NONE = "none"
POSES_CHOICES: tuple[str, ...] = (POSES_DATASET, POSES_NONE)


def scans_relpath(index: int) -> str:
    """The path of scans group `index` relative to the output root, as `frames.shard` stores it."""
    return SCANS_PATTERN.format(index=index)


def _offsets() -> ArraySpec:
    return ArraySpec("offsets", "int64", ("S+1",), "scan i owns rows offsets[i]:offsets[i+1] of `points`")


SCAN_POINTS = SubgroupSpec(
    "points",
    "The LiDAR points of every scan, concatenated in the order of attr sample_tokens.",
    (
        ArraySpec(
            "xyz", "float32", ("N", 3), "point coordinates", unit="m", frame=_LIDAR, offsets="points/offsets"
        ),
        ArraySpec(
            "intensity", "float32", ("N",),
            "reflectance as the sensor reports it (nuScenes: 0..255; SemanticKITTI remission: 0..1)",
            offsets="points/offsets",
        ),
        ArraySpec(
            "ring", "uint8", ("N",), "laser ring (beam) index; 0 where the dataset does not say "
            "(SemanticKITTI)", offsets="points/offsets",
        ),
        ArraySpec(
            "label", "uint8", ("N",),
            "the dataset's learning class 1..C (C = len(attr class_names)), 0 = ignore or unlabelled",
            offsets="points/offsets", value_range=(0, 255),
        ),
        _offsets(),
    ),
)

SCAN_CALIB = SubgroupSpec(
    "calib",
    "Per-scan pose and time, one row per scan (no offsets).",
    (
        ArraySpec(
            "global_from_lidar", "float64", ("S", 4, 4),
            "scan LiDAR frame -> global frame (nuScenes: the map frame; SemanticKITTI: the LiDAR frame of "
            "the sequence's first scan, from poses.txt); the identity, and no pose, where attr poses is none",
            unit="m", frame="global <- LiDAR",
        ),
        ArraySpec(
            "timestamp_us", "int64", ("S",),
            "scan timestamp (nuScenes: since the Unix epoch; SemanticKITTI: since the sequence start, "
            "from times.txt)", unit="us",
        ),
    ),
)

SCANS = GroupSpec(
    id="superflow.scans",
    version=3,
    produced_by="write",
    path=SCANS_PATTERN,
    description=(
        "Labelled LiDAR scans for downstream training and evaluation (linear probing, fine-tuning, mIoU "
        "with temporal voting): a camera-free subset of the training shard layout. The `write` stage of the "
        "scans layout (`superflow-pipeline run` on a camera-free dataset such as SemanticKITTI, or with "
        "output.layout=scans; `superflow-pipeline scans` is an alias) writes one group per work unit into "
        "an output folder of its own, beside that folder's frames.parquet (one superflow.frames row per "
        "scan), manifest.parquet and config.yaml."
    ),
    dims=(
        DimSpec("S", "scans in the group"),
        DimSpec("N", "points, summed over the group's scans"),
    ),
    subgroups=(SCAN_POINTS, SCAN_CALIB),
    attrs=(
        AttrSpec("dataset", "str", "dataset name and version, e.g. semantickitti or nuscenes/v1.0-mini"),
        AttrSpec("sample_tokens", "str_list", "token of each scan, in storage order", dim="S"),
        AttrSpec("class_names", "str_list", "name of label id i+1; 0 is ignore; any length C"),
        AttrSpec("poses", "str", "whether calib/global_from_lidar is a pose: `dataset` (the dataset's pose of "
                 "each scan in one frame per scene; temporal voting may use it) or `none` (no usable poses: the "
                 "identity is stored, and evaluate does not vote)", choices=POSES_CHOICES),
    ),
)
