"""The training shards: one Zarr v3 group per shard of S samples, declared array by array.

Conventions that hold for every array here:
- Variable-length per-sample data is stored flat, concatenated over the shard's samples in the order of
  the `sample_tokens` attribute, with an int64 `offsets` array of length S+1 per sub-group: sample i owns
  rows offsets[i]:offsets[i+1] (offsets[0] = 0, offsets[S] = the arrays' length).
- Ids are sample-local: `superpoint` values and `pairs/point_index` restart at 0 in every sample, so a
  sample can be sliced out and used without rebasing anything.
- Points are in the keyframe's LiDAR frame at the keyframe's LiDAR timestamp, in metres.
- Transforms are `target_from_source`, 4x4 float64, row-major, applied as target = T @ [x, y, z, 1].
- The cameras and the classes are the data's own (since v3): C cameras, named by the attribute
  `camera_channels` (nuScenes' six, Waymo's five), and K learning classes named by `class_names`
  (nuScenes-lidarseg's 16, Waymo's 22); camera indices and labels are checked against them on write.
"""

from __future__ import annotations

from superflow.schemas.spec import ArraySpec, AttrSpec, DimSpec, GroupSpec, SubgroupSpec

SHARD_DIR = "shards"
SHARD_PATTERN = SHARD_DIR + "/shard-{index:05d}.zarr"

_INT32_MAX = 2**31 - 1
_LIDAR = "LiDAR (keyframe, at its timestamp)"
_C = "C"


def shard_relpath(index: int) -> str:
    """The path of shard `index` relative to the output root, as `frames.shard` stores it."""
    return SHARD_PATTERN.format(index=index)


def _offsets(rows: str) -> ArraySpec:
    return ArraySpec(
        "offsets", "int64", ("S+1",), f"sample i owns rows offsets[i]:offsets[i+1] of this sub-group's {rows}"
    )


POINTS = SubgroupSpec(
    "points",
    "The keyframe LiDAR sweep of every sample (the sparse cloud the trainer learns on).",
    (
        ArraySpec(
            "xyz", "float32", ("N", 3), "point coordinates", unit="m", frame=_LIDAR, offsets="points/offsets"
        ),
        ArraySpec(
            "intensity", "float32", ("N",), "reflectance as the sensor reports it (nuScenes: 0..255)",
            offsets="points/offsets",
        ),
        ArraySpec(
            "ring", "uint8", ("N",), "laser ring (beam) index (nuScenes: 0..31)", offsets="points/offsets"
        ),
        ArraySpec(
            "label", "uint8", ("N",), "semantic class id 1..K (attr class_names), 0 = ignore",
            offsets="points/offsets", value_range=(0, 255), below="K+1",
        ),
        ArraySpec(
            "superpoint", "int32", ("N",),
            "sample-local superpixel id 0..M_i-1 (row of superpixels/features) the point projects into, "
            "-1 where it falls in no superpixel",
            offsets="points/offsets", indexes="superpixels/offsets", value_range=(-1, _INT32_MAX),
        ),
        _offsets("points"),
    ),
)

DENSE = SubgroupSpec(
    "dense",
    "The keyframe plus up to K motion-compensated previous sweeps (attr num_sweeps): the keyframe's own "
    "points first, in the order of `points`, then each sweep, nearest first.",
    (
        ArraySpec(
            "xyz", "float32", ("D", 3), "point coordinates, sweeps motion-compensated into the keyframe",
            unit="m", frame=_LIDAR, offsets="dense/offsets",
        ),
        ArraySpec(
            "intensity", "float32", ("D",), "reflectance as the sensor reports it", offsets="dense/offsets"
        ),
        ArraySpec(
            "time_lag_s", "float32", ("D",),
            "keyframe time minus the point's sweep time (0 for keyframe points)",
            unit="s", offsets="dense/offsets", value_range=(0.0, float("inf")),
        ),
        ArraySpec(
            "superpoint", "int32", ("D",),
            "sample-local superpixel id of the keyframe's superpixels the point projects into, or -1",
            offsets="dense/offsets", indexes="superpixels/offsets", value_range=(-1, _INT32_MAX),
        ),
        _offsets("dense points"),
    ),
)

PAIRS = SubgroupSpec(
    "pairs",
    "Point-to-pixel correspondences: every (keyframe point, camera) with the point in front of the camera "
    "and inside its image.",
    (
        ArraySpec(
            "point_index", "int32", ("P",), "sample-local row of the point in `points`",
            offsets="pairs/offsets", indexes="points/offsets", value_range=(0, _INT32_MAX),
        ),
        ArraySpec(
            "camera", "uint8", ("P",), "camera index 0..C-1 (attr camera_channels)",
            offsets="pairs/offsets", value_range=(0, 255), below=_C,
        ),
        ArraySpec(
            "uv", "float32", ("P", 2),
            "pixel coordinates (u along the width, v along the height; (0, 0) is the top-left image corner), "
            "0 <= u < W, 0 <= v < H in the full-resolution image",
            unit="px", frame="image of `camera`", offsets="pairs/offsets",
        ),
        _offsets("pairs"),
    ),
)

SUPERPIXELS = SubgroupSpec(
    "superpixels",
    "One row per superpixel of each sample; a superpixel's id is its sample-local row (0..M_i-1).",
    (
        ArraySpec(
            "camera", "int16", ("M",),
            "camera index 0..C-1, or -1 for a superpixel shared across views (semantic backends)",
            offsets="superpixels/offsets", value_range=(-1, 2**15 - 1), below=_C,
        ),
        ArraySpec(
            "class_id", "int16", ("M",), "semantic class of the backend's prompt vocabulary, -1 for SLIC",
            offsets="superpixels/offsets", value_range=(-1, 2**15 - 1),
        ),
        ArraySpec(
            "pixel_count", "int32", ("M",), "pixels in the superpixel, over all its views",
            offsets="superpixels/offsets", value_range=(0, _INT32_MAX),
        ),
        ArraySpec(
            "point_count", "int32", ("M",), "keyframe points whose `points/superpoint` is this id",
            offsets="superpixels/offsets", value_range=(0, _INT32_MAX),
        ),
        _offsets("superpixels"),
    ),
)

FEATURES = SubgroupSpec(
    "features",
    "Frozen-teacher image features average-pooled over each superpixel's pixels, row for row with "
    "`superpixels` (same offsets).",
    (
        ArraySpec(
            "pooled", "float16", ("M", "E"), "mean teacher feature of the superpixel, not normalised",
            offsets="features/offsets",
        ),
        ArraySpec(
            "offsets", "int64", ("S+1",), "a copy of superpixels/offsets",
            equal_to="superpixels/offsets",
        ),
    ),
)

CALIB = SubgroupSpec(
    "calib",
    "Per-sample calibration and pose, one row per sample (no offsets).",
    (
        ArraySpec(
            "cam_from_lidar", "float64", ("S", _C, 4, 4),
            "keyframe LiDAR frame (LiDAR time) -> camera frame (camera time), through ego and global poses",
            frame="camera <- LiDAR",
        ),
        ArraySpec(
            "intrinsics", "float64", ("S", _C, 3, 3),
            "pinhole K: pixel = K @ p_cam / p_cam[2] (for a camera with lens distortion, Waymo's, K after the "
            "distortion of the normalised coordinates; pairs/uv hold the projection as made)", unit="px",
        ),
        ArraySpec("image_size", "int32", ("S", _C, 2), "image (width, height)", unit="px"),
        ArraySpec(
            "global_from_lidar", "float64", ("S", 4, 4), "keyframe LiDAR frame -> global (map) frame",
            unit="m", frame="global <- LiDAR",
        ),
        ArraySpec("timestamp_us", "int64", ("S",), "keyframe LiDAR timestamp", unit="us since Unix epoch"),
    ),
)

SHARD = GroupSpec(
    id="superflow.shard",
    version=3,
    produced_by="write",
    path=SHARD_PATTERN,
    description=(
        "One training shard: S samples (whole scenes or time-ordered chunks of one), everything the "
        "trainer needs for them, so training reads no raw dataset file."
    ),
    dims=(
        DimSpec("S", "samples (keyframes) in the shard"),
        DimSpec("N", "keyframe points, summed over the shard's samples"),
        DimSpec("D", "dense points (keyframe + sweeps), summed over samples"),
        DimSpec("P", "point-to-pixel pairs, summed over samples"),
        DimSpec("M", "superpixels, summed over samples"),
        DimSpec("E", "teacher feature dimension (attr feature_dim)"),
        DimSpec("C", "cameras (attr camera_channels): the dataset's, e.g. 6 for nuScenes, 5 for Waymo"),
        DimSpec("K", "learning classes (attr class_names): the dataset's, e.g. 16 for nuScenes, 22 for Waymo"),
    ),
    subgroups=(POINTS, DENSE, PAIRS, SUPERPIXELS, FEATURES, CALIB),
    attrs=(
        AttrSpec("dataset", "str", "dataset name and version, e.g. nuscenes/v1.0-mini"),
        AttrSpec("sample_tokens", "str_list", "sample token of each sample, in storage order", dim="S"),
        AttrSpec("camera_channels", "str_list", "camera channel of each camera index", dim=_C),
        AttrSpec("class_names", "str_list", "name of label id i+1; 0 is ignore", dim="K"),
        AttrSpec("num_sweeps", "int", "K, previous sweeps aggregated into `dense` (fewer at a scene start)"),
        AttrSpec("superpixel_backend", "str", "superpixel backend name, e.g. slic"),
        AttrSpec("teacher", "str", "frozen image teacher, e.g. dinov2_vitb14 or demo-random-init"),
        AttrSpec("feature_dim", "int", "E, the teacher feature dimension", dim="E"),
        AttrSpec(
            "config_fingerprint", "str", "fingerprint of the config slice and inputs that built the shard"
        ),
    ),
)
