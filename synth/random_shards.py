"""Random data that satisfies a spec: for the schemas' round-trip tests, benchmarks and trainer tests without
a pipeline.

Everything is derived from the declaration (offsets from per-sample counts, sample-local indices below
their sample's row count, values inside `value_range`), so a new spec gets test data for free.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from superflow.schemas.constants import CAMERA_CHANNELS, CLASS_NAMES
from superflow.schemas.errors import SchemaError
from superflow.schemas.shards import SHARD, shard_relpath
from superflow.schemas.spec import ArraySpec, AttrSpec, GroupSpec, TableSpec, parse_dim
from superflow.synth.shard_folder import SyntheticShard, write_output_folder

_INT_SPAN = 1000  # keep random ints small so the data stays readable in a failing test


def random_group_data(
    spec: GroupSpec,
    rng: np.random.Generator,
    *,
    samples: int = 3,
    max_rows: int = 20,
    fixed_dims: Mapping[str, int] | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, attrs) for `write_group`: `samples` samples, 1..max_rows rows per sample per offsets.

    Dims that no offsets array splits (such as E) get `fixed_dims[name]`, the length of an `attrs` list
    that gives them (the cameras C of `camera_channels`), or 8. `attrs` overrides the generated attribute
    values (which are placeholders such as "dataset-0"). Values stay below the dim of an array's `below`.
    """
    given = {a.dim: len(attrs[a.name]) for a in spec.attrs if a.dim and a.kind == "str_list" and a.name in (attrs or {})}
    fixed = {"S": samples, **given, **(fixed_dims or {})}
    counts: dict[str, np.ndarray] = {}
    for _, arr in spec.arrays():
        if arr.offsets:
            name, _ = parse_dim(arr.shape[0])
            if name is not None and name not in counts:
                counts[name] = rng.integers(1, max_rows + 1, size=samples)
    dims = {name: int(c.sum()) for name, c in counts.items()}
    for dim in spec.dims:
        dims.setdefault(dim.name, fixed.get(dim.name, 8))
    arrays: dict[str, np.ndarray] = {}
    by_path = dict(spec.arrays())
    for path, arr in spec.arrays():
        if path in spec.offsets_paths():
            rows_dim = _rows_dim(spec, path)
            arrays[path] = np.concatenate([[0], np.cumsum(counts[rows_dim])]).astype(np.int64)
    for path, arr in spec.arrays():
        if path in arrays:
            continue
        shape = tuple(_size(d, dims) for d in arr.shape)
        if arr.indexes:
            own = np.diff(arrays[arr.offsets])
            limit = np.repeat(np.diff(arrays[arr.indexes]), own)
            arrays[path] = np.floor(rng.random(shape) * limit).astype(arr.dtype)
        else:
            arrays[path] = _random_values(by_path[path], shape, rng, dims)
    out_attrs = {a.name: _attr_value(a, dims) for a in spec.attrs}
    out_attrs.update(attrs or {})
    return arrays, out_attrs


def _rows_dim(spec: GroupSpec, offsets_path: str) -> str:
    for _, arr in spec.arrays():
        if arr.offsets == offsets_path:
            name, _ = parse_dim(arr.shape[0])
            if name is not None:
                return name
    raise SchemaError(f"offsets array {offsets_path} indexes no array with a symbolic first dim")


def _size(dim: int | str, dims: Mapping[str, int]) -> int:
    name, plus = parse_dim(dim)
    return plus if name is None else dims[name] + plus


def _random_values(arr: ArraySpec, shape: tuple[int, ...], rng: np.random.Generator,
                   dims: Mapping[str, int]) -> np.ndarray:
    dtype = np.dtype(arr.dtype)
    low, high = arr.value_range if arr.value_range is not None else (None, None)
    if arr.below:
        high = min(high if high is not None else np.inf, _size(arr.below, dims) - 1)
    if dtype.kind == "f":
        lo = 0.0 if low is None or not np.isfinite(low) else float(low)
        hi = lo + 100.0 if high is None or not np.isfinite(high) else float(high)
        return rng.uniform(lo, hi, size=shape).astype(dtype)
    info = np.iinfo(dtype)
    lo = int(info.min if low is None else low)
    lo = max(lo, -_INT_SPAN)
    hi = min(int(info.max if high is None else high), lo + _INT_SPAN)
    return rng.integers(lo, hi, size=shape, endpoint=True).astype(dtype)


def _attr_value(attr: AttrSpec, dims: Mapping[str, int]) -> Any:
    if attr.kind == "int":
        return dims[attr.dim] if attr.dim else 1
    if attr.kind == "str_list":
        n = dims[attr.dim] if attr.dim else (attr.length or 2)
        return [f"{attr.name}-{i}" for i in range(n)]
    return attr.choices[0] if attr.choices else f"{attr.name}-0"


def random_table_data(spec: TableSpec, rng: np.random.Generator, *, rows: int = 5) -> dict[str, Any]:
    """A column mapping for `write_table`: `rows` rows; nullable columns get a null in every other row."""
    data: dict[str, Any] = {}
    for col in spec.columns:
        t = col.type
        if pa.types.is_string(t):
            if col.choices:
                picks = rng.integers(0, len(col.choices), size=rows)
                values = [col.choices[k].replace("*", "reason") for k in picks]
            else:
                values = [f"{col.name}-{i}" for i in range(rows)]
            data[col.name] = [None if col.nullable and i % 2 else v for i, v in enumerate(values)]
        elif pa.types.is_fixed_size_list(t):
            item = np.dtype(t.value_type.to_pandas_dtype())
            data[col.name] = rng.standard_normal((rows, t.list_size)).astype(item)
        elif pa.types.is_integer(t):
            data[col.name] = rng.integers(-_INT_SPAN, _INT_SPAN, size=rows).astype(t.to_pandas_dtype())
        elif pa.types.is_floating(t):
            data[col.name] = rng.standard_normal(rows).astype(t.to_pandas_dtype())
        else:
            raise SchemaError(f"random_table_data: no generator for column {col.name!r} of type {t}")
    return data


def write_synthetic_output(
    root: str | os.PathLike[str],
    rng: np.random.Generator,
    *,
    shards: int = 1,
    samples_per_shard: int = 3,
    feature_dim: int = 8,
) -> dict[str, Any]:
    """Write a small, mutually consistent output directory: shards, frames.parquet and manifest.parquet.

    Frames agree with the shards (shard path, index, counts, pose, neighbours, teacher); values inside
    the arrays are random. Returns {"shards": [arrays of shard 0, ...], "frames": `frames_columns` of
    the rows (global_from_lidar as an (n, 16) float64 array)}.
    """
    written: list[SyntheticShard] = []
    for index in range(shards):
        tokens = [f"sample-{index:05d}-{i:03d}" for i in range(samples_per_shard)]
        arrays, attrs = random_group_data(
            SHARD,
            rng,
            samples=samples_per_shard,
            fixed_dims={"E": feature_dim},
            attrs={
                "dataset": "synthetic",
                "sample_tokens": tokens,
                "camera_channels": list(CAMERA_CHANNELS),
                "class_names": list(CLASS_NAMES),
                "superpixel_backend": "slic",
                "teacher": "demo-random-init",
            },
        )
        # Keyframes 0.5 s apart, as in nuScenes.
        start_us = 1_600_000_000_000_000 + index * 3_600_000_000
        arrays["calib/timestamp_us"] = start_us + 500_000 * np.arange(samples_per_shard, dtype=np.int64)
        # Every sample is a scene of its own by name (scene names count on over the shards).
        first = index * samples_per_shard
        names = [f"scene-{first + i:04d}" for i in range(samples_per_shard)]
        written.append(SyntheticShard(arrays, attrs, f"scene-of-{shard_relpath(index)}", names))
    frames = write_output_folder(root, written)
    return {"shards": [dict(shard.arrays) for shard in written], "frames": frames}
