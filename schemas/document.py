"""Generate docs/SHARDS.md from the declarations in `ALL_SPECS`.

Run `python -m superflow.schemas.document > docs/SHARDS.md` after changing any spec; a test fails while
the committed document differs from the generated one. The recipe at the end is executed by that test
against a synthetic output directory, so it cannot rot.
"""

from __future__ import annotations

import sys

import numpy as np

from superflow.schemas.catalog import ALL_SPECS
from superflow.schemas.constants import CAMERA_CHANNELS, CLASS_NAMES, IGNORE_LABEL
from superflow.schemas.spec import (
    PARQUET_ID_KEY,
    PARQUET_VERSION_KEY,
    ZARR_ID_ATTR,
    ZARR_VERSION_ATTR,
    ArraySpec,
    ArtifactSpec,
    GroupSpec,
    TableSpec,
    format_shape,
    parse_dim,
)

REGENERATE = "python -m superflow.schemas.document > docs/SHARDS.md"

RAW_RECIPE = '''\
from pathlib import Path

import dask.array as da
import dask.dataframe as dd
import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import zarr

root = Path("out")  # the pipeline's output directory

# The frame index. Schema id and version sit in the Parquet key-value metadata.
frames = pq.read_table(root / "frames.parquet")
schema_id = frames.schema.metadata[b"superflow.schema_id"].decode()  # "superflow.frames"
ok = frames.filter(pc.equal(frames["status"], "ok"))
row = ok.slice(0, 1).to_pylist()[0]
global_from_lidar = np.asarray(row["global_from_lidar"]).reshape(4, 4)

# One sample of its shard: slice each sub-group with that sub-group's offsets.
shard = zarr.open_group(root / row["shard"], mode="r")
i = row["index_in_shard"]
p0, p1 = shard["points/offsets"][i : i + 2]
xyz = shard["points/xyz"][p0:p1]  # (n_i, 3) float32, LiDAR frame, metres
superpoint = shard["points/superpoint"][p0:p1]  # sample-local superpixel id, -1 = none
m0, m1 = shard["superpixels/offsets"][i : i + 2]
pooled = shard["features/pooled"][m0:m1]  # (m_i, E) float16, row k = superpixel k
teacher_feature_per_point = pooled[superpoint[superpoint >= 0]]
cam_from_lidar = shard["calib/cam_from_lidar"][i]  # (C, 4, 4) float64, C = len(camera_channels)
camera_names = shard.attrs["camera_channels"]

# Out of core with dask: the frame index as a dataframe, any array as a lazy dask array.
df = dd.read_parquet(root / "frames.parquet", columns=["sample_token", "shard", "num_points", "status"])
points_per_shard = df[df.status == "ok"].groupby("shard").num_points.sum().compute()
xyz_all = da.from_zarr(str(root / row["shard"]), component="points/xyz")  # (N, 3), lazy
lower, upper = da.compute(xyz_all.min(axis=0), xyz_all.max(axis=0))
'''

CHECKED_RECIPE = '''\
from superflow.schemas import FRAMES, SHARD, open_group, read_table, sample_slice

frames = read_table(root / "frames.parquet", FRAMES)  # SchemaVersionError names the stage to re-run
shard = open_group(root / row["shard"], SHARD)  # checks dtypes, shapes, offsets and attributes
rows = sample_slice(shard["points/offsets"][:], row["index_in_shard"])
xyz = shard["points/xyz"][rows]
'''


def render() -> str:
    """The whole of docs/SHARDS.md."""
    parts = [
        _intro(),
        _layout(),
        _conventions(),
        *(_spec_section(spec) for spec in ALL_SPECS),
        _recipe(),
    ]
    return "\n".join(parts)


def _intro() -> str:
    return (
        "# SuperFlow artifacts\n\n"
        f"<!-- Generated from superflow.schemas by `{REGENERATE}`; do not edit by hand. -->\n\n"
        "The files below are the only contract between `superflow.pipeline`, which writes them, and\n"
        "`superflow.trainer`, which reads them. Every artifact is declared once in `schemas/` (listed in\n"
        "`superflow.schemas.catalog.ALL_SPECS`) with a schema id and version; this page is generated\n"
        "from those declarations.\n"
    )


def _layout() -> str:
    lines = ["## Layout", "", "```text", "<output>/"]
    for spec in ALL_SPECS:
        depth = spec.path.count("/")
        for level, part in enumerate(spec.path.split("/")[:-1]):
            entry = "    " * (level + 1) + part + "/"
            if entry not in lines:
                lines.append(entry)
        name = spec.path.split("/")[-1]
        if "{index" in name:
            name = name.format(index=0) + " ..."
        lines.append("    " * (depth + 1) + f"{name:<28} {spec.id} v{spec.version}")
        if isinstance(spec, GroupSpec):
            for sub in spec.subgroups:
                names = " ".join(a.name for a in sub.arrays)
                lines.append("    " * (depth + 2) + f"{sub.name + '/':<16} {names}")
    lines += ["    " + f"{'config.yaml':<28} the resolved pipeline config (no schema; what a re-run and inspect read)",
              "    " + f"{'work/':<28} the pipeline's stage store (no schema: see below)", "```", "", WORK_FOLDER, ""]
    return "\n".join(lines)


WORK_FOLDER = (
    "`<output>/work/` is the pipeline's own store, not part of this contract: every stage's intermediate\n"
    "outputs per work unit (`work/stages/<stage>/<unit>.npz`, with a `.json` sidecar holding its\n"
    "fingerprint), which make a re-run skip what is up to date and a killed run resume. It is often several\n"
    "times the shards' size (camera superpixel maps, teacher feature maps). The trainer never reads it, so\n"
    "once a run has finished it is safe to delete; the price is that the next `superflow-pipeline run` on\n"
    "that folder recomputes every stage, and `inspect --png` draws no superpixel boundaries."
)


def _conventions() -> str:
    classes = "\n".join(f"| {i + 1} | {name} |" for i, name in enumerate(CLASS_NAMES))
    cameras = "\n".join(f"| {i} | {name} |" for i, name in enumerate(CAMERA_CHANNELS))
    return f"""## Conventions

- **Samples and offsets.** A shard holds S samples (keyframes) in the order of its `sample_tokens`
  attribute; `frames.index_in_shard` is that position. Variable-length data is stored flat,
  concatenated over the samples, and each sub-group has an int64 `offsets` array of length S+1:
  sample i owns rows `offsets[i]:offsets[i+1]`, `offsets[0] = 0` and `offsets[S]` is the arrays'
  length. Offsets never decrease (a sample may own zero rows).
- **Sample-local ids.** `superpoint` values and `pairs/point_index` restart at 0 in every sample:
  they are rows *within the sample's slice* of `superpixels`/`features` and `points`.
  -1 means "none".
- **Frames and units.** Points are in the keyframe's LiDAR frame at its timestamp, in metres.
  Transforms are named `target_from_source`, 4x4 float64, row-major, applied as
  `target = T @ [x, y, z, 1]`. Times are int64 microseconds (`*_us`) or float seconds (`*_s`).
- **Schema id and version.** Parquet files store them in the key-value metadata
  (`{PARQUET_ID_KEY}`, `{PARQUET_VERSION_KEY}`); Zarr groups in the group attributes
  (`{ZARR_ID_ATTR}`, `{ZARR_VERSION_ATTR}`). The readers in `superflow.schemas` refuse another id or
  version with a `SchemaVersionError` that names the stage to re-run
  (`superflow-pipeline run --stage <name> --force`).
- **Storage.** Zarr v3, Zstd-compressed chunks of about 1 MiB along the first axis, each array in a
  single zarr v3 shard file. Parquet files are zstd-compressed.
- **Integrity (since shard and scans v2).** Every chunk ends with a CRC-32C of its compressed bytes
  (zarr v3's `crc32c` codec, after `zstd`), and every chunk of the grid is stored, empty ones
  included, so a flipped byte or a missing chunk file is a `CorruptChunkError` naming the group and
  the array, never garbage or fill values. `superflow-pipeline validate` reads every chunk.
- **Atomic writes.** Every artifact is written under a hidden sibling `.NAME.tmp-*` and renamed into
  place, so a reader never sees a partial artifact; leftovers of an interrupted run are safe to
  delete.

Labels (`points/label`) are the dataset's learning classes, named by the attribute `class_names`:
{IGNORE_LABEL} = ignore, then 1..K. A nuScenes shard holds the 16 nuScenes-lidarseg classes below; a
Waymo shard its 22 (TYPE_CAR .. TYPE_SIDEWALK, TYPE_UNDEFINED as ignore); a scans group any number.

| id | nuScenes class |
|---:|---|
{classes}

Cameras (`pairs/camera`, `superpixels/camera`, the camera axis C of `calib/*`) are the dataset's, named by
the attribute `camera_channels` (since shard v3). A nuScenes shard holds the six below; a Waymo shard
FRONT, FRONT_LEFT, FRONT_RIGHT, SIDE_LEFT, SIDE_RIGHT (camera indices 0..4).

| index | nuScenes channel |
|---:|---|
{cameras}
"""


def _spec_section(spec: ArtifactSpec) -> str:
    head = (
        f"## `{spec.path}` — {spec.id} v{spec.version}\n\n{spec.description}\n\n"
        f"Produced by stage `{spec.produced_by}`; {spec.rerun_hint()}.\n"
    )
    if isinstance(spec, TableSpec):
        return head + "\n" + _table_columns(spec)
    return head + "\n" + _group_body(spec)


def _cell(text: str) -> str:
    return text.replace("|", "\\|") if text else "—"


def _table_columns(spec: TableSpec) -> str:
    rows = ["| column | type | nullable | unit / frame | meaning |", "|---|---|---|---|---|"]
    for col in spec.columns:
        where = " / ".join(x for x in (col.unit, col.frame) if x)
        meaning = col.description + (f" (one of {', '.join(col.choices)})" if col.choices else "")
        nullable = "yes" if col.nullable else "no"
        cells = (f"`{col.name}`", _cell(str(col.type)), nullable, _cell(where), _cell(meaning))
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _group_body(spec: GroupSpec) -> str:
    out = ["Dims:", "", "| dim | meaning |", "|---|---|"]
    out += [f"| {d.name} | {d.description} |" for d in spec.dims]
    for sub in spec.subgroups:
        out += ["", f"### `{sub.name}/`", "", sub.description, ""]
        out += ["| array | dtype | shape | unit / frame | offsets | values | meaning |", "|---" * 7 + "|"]
        for arr in sub.arrays:
            where = " / ".join(x for x in (arr.unit, arr.frame) if x)
            values = _value_range(arr)
            if arr.indexes:
                values += f" row of the sample in `{arr.indexes.rsplit('/', 1)[0]}`"
            if arr.equal_to:
                values += f" equals `{arr.equal_to}`"
            offsets = f"`{arr.offsets}`" if arr.offsets else ""
            out.append(
                f"| `{arr.name}` | {arr.dtype} | {format_shape(arr.shape)} | {_cell(where)} | "
                f"{_cell(offsets)} | {_cell(values.strip())} | {_cell(arr.description)} |"
            )
    out += ["", "Group attributes (besides the schema id and version):", ""]
    out += ["| attribute | kind | meaning |", "|---|---|---|"]
    for attr in spec.attrs:
        extra = f"; length {attr.length}" if attr.length else ""
        if attr.dim:
            extra += f"; length {attr.dim}" if attr.kind == "str_list" else f"; equals {attr.dim}"
        if attr.choices:
            extra += "; one of " + ", ".join(f"`{c}`" for c in attr.choices)
        out.append(f"| `{attr.name}` | {attr.kind} | {_cell(attr.description + extra)} |")
    return "\n".join(out) + "\n"


def _value_range(arr: ArraySpec) -> str:
    """"[0, 16]", "[0, C-1]" for a bound by a dim, or ">= -1" where the upper end is only the dtype's own limit."""
    if arr.value_range is None:
        return ""
    low, high = arr.value_range
    if arr.below:
        name, plus = parse_dim(arr.below)
        top = name if plus == 1 else f"{name}{plus - 1:+d}"
        return f"[{low}, {top}]"
    dtype = np.dtype(arr.dtype)
    top = np.iinfo(dtype).max if dtype.kind in "iu" else np.inf
    return f">= {low}" if high >= top else f"[{low}, {high}]"


def _recipe() -> str:
    return (
        "## Reading the artifacts\n\n"
        "With plain pyarrow, zarr and dask (no SuperFlow code needed):\n\n"
        f"```python\n{RAW_RECIPE}```\n\n"
        "With `superflow.schemas`, which validates on open:\n\n"
        f"```python\n{CHECKED_RECIPE}```\n\n"
        "For tests, `superflow.synth.random_shards.write_synthetic_output(root, rng)` writes a small\n"
        "output directory (shards, frames, manifest) that satisfies every declaration above.\n"
    )


def main() -> None:
    """Write the document to stdout."""
    sys.stdout.write(render())


if __name__ == "__main__":
    main()
