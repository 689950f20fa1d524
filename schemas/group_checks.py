"""Pure checks of Zarr group contents against a `GroupSpec`: no I/O, numpy in, SchemaError out.

Structural checks (dtype, rank, symbolic dims, offsets, attributes) run on write and on open; value
checks (ranges, sample-local indices) need every value, so they run on write only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from superflow.schemas.errors import SchemaError
from superflow.schemas.spec import ArraySpec, GroupSpec, format_shape, parse_dim


def check_members(found: set[str], spec: GroupSpec, where: str) -> None:
    """Every declared array is present and nothing undeclared is."""
    declared = [p for p, _ in spec.arrays()]
    missing = [p for p in declared if p not in found]
    extra = sorted(found - set(declared))
    if missing:
        raise SchemaError(f"{where}: missing array(s) {missing} declared by {spec.id} v{spec.version}")
    if extra:
        raise SchemaError(f"{where}: undeclared array(s) {extra}; add them to the {spec.id} spec first")


def check_dtype(path: str, arr: ArraySpec, dtype: np.dtype, where: str) -> None:
    """The array's dtype is exactly the declared one (no silent casts)."""
    if np.dtype(dtype) != np.dtype(arr.dtype):
        raise SchemaError(f"{where}: array {path} has dtype {np.dtype(dtype)}, declared {arr.dtype}")


def resolve_dims(
    spec: GroupSpec, shapes: Mapping[str, tuple[int, ...]], where: str
) -> dict[str, int]:
    """Bind every symbolic dim to a size, checking ranks, literal sizes and agreement between arrays."""
    sizes: dict[str, int] = {}
    bound_by: dict[str, str] = {}
    for path, arr in spec.arrays():
        shape = tuple(shapes[path])
        if len(shape) != len(arr.shape):
            raise SchemaError(
                f"{where}: array {path} has rank {len(shape)} (shape {shape}), "
                f"declared rank {len(arr.shape)} {format_shape(arr.shape)}"
            )
        for axis, (dim, size) in enumerate(zip(arr.shape, shape, strict=True)):
            name, plus = parse_dim(dim)
            if name is None:
                if size != plus:
                    raise SchemaError(f"{where}: array {path} axis {axis} has size {size}, declared {plus}")
                continue
            value = size - plus
            if value < 0:
                raise SchemaError(
                    f"{where}: array {path} axis {axis} has size {size} < {plus}, declared {dim}"
                )
            if name in sizes and sizes[name] != value:
                raise SchemaError(
                    f"{where}: array {path} axis {axis} gives {name}={value}, "
                    f"but {bound_by[name]} gives {name}={sizes[name]}"
                )
            sizes.setdefault(name, value)
            bound_by.setdefault(name, path)
    return sizes


def check_offsets(
    spec: GroupSpec,
    offsets: Mapping[str, np.ndarray],
    shapes: Mapping[str, tuple[int, ...]],
    where: str,
) -> None:
    """Offsets start at 0, never decrease, and end at the length of every array they index."""
    for path, values in offsets.items():
        values = np.asarray(values)
        if len(values) == 0 or values[0] != 0:
            raise SchemaError(f"{where}: offsets array {path} must start at 0 (got {values[:1].tolist()})")
        if np.any(np.diff(values) < 0):
            bad = int(np.flatnonzero(np.diff(values) < 0)[0])
            raise SchemaError(f"{where}: offsets array {path} decreases at sample {bad}")
    for path, arr in spec.arrays():
        if arr.offsets:
            end, rows = int(offsets[arr.offsets][-1]), shapes[path][0]
            if end != rows:
                raise SchemaError(
                    f"{where}: offsets array {arr.offsets} ends at {end} but array {path} has {rows} rows"
                )
        if arr.equal_to and not np.array_equal(offsets[path], offsets[arr.equal_to]):
            raise SchemaError(f"{where}: offsets array {path} must equal {arr.equal_to}")


def check_attrs(attrs: Mapping[str, Any], spec: GroupSpec, dims: Mapping[str, int], where: str) -> dict[str, int]:
    """Every declared attribute is present, of its kind, and consistent with the dims it names; returns the
    dims with those that only an attribute gives (a "str_list" length, an "int") bound to it."""
    dims = dict(dims)
    for attr in spec.attrs:
        if attr.name not in attrs:
            raise SchemaError(f"{where}: missing attribute {attr.name!r} declared by {spec.id}")
        value = attrs[attr.name]
        if attr.kind == "str":
            ok = isinstance(value, str)
        elif attr.kind == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif attr.kind == "str_list":
            ok = isinstance(value, list | tuple) and all(isinstance(v, str) for v in value)
        else:
            raise SchemaError(f"{where}: attribute {attr.name!r} has unknown kind {attr.kind!r}")
        if not ok:
            raise SchemaError(f"{where}: attribute {attr.name!r} must be {attr.kind}, got {value!r:.80}")
        if attr.choices and value not in attr.choices:
            raise SchemaError(f"{where}: attribute {attr.name!r} is {value!r:.80}, {spec.id} allows {list(attr.choices)}")
        if attr.length and len(value) != attr.length:
            raise SchemaError(
                f"{where}: attribute {attr.name!r} has {len(value)} entries, {spec.id} declares {attr.length}"
            )
        if attr.dim:
            got = len(value) if attr.kind == "str_list" else value
            dims.setdefault(attr.dim, got)
            if got != dims[attr.dim]:
                raise SchemaError(
                    f"{where}: attribute {attr.name!r} gives {got} for {attr.dim}, "
                    f"the arrays give {dims[attr.dim]}"
                )
    return dims


def check_values(spec: GroupSpec, arrays: Mapping[str, np.ndarray], where: str,
                 dims: Mapping[str, int] | None = None) -> None:
    """Write-time value checks: inclusive value ranges, upper bounds by a dim (`below`, `dims` from
    `check_attrs`) and sample-local indices within their sample."""
    for path, arr in spec.arrays():
        values = arrays[path]
        if arr.value_range is not None and values.size:
            low, high = arr.value_range
            vmin, vmax = values.min(), values.max()
            if vmin < low or vmax > high:
                raise SchemaError(
                    f"{where}: array {path} holds values in [{vmin}, {vmax}], allowed [{low}, {high}]"
                )
        if arr.below and values.size:
            name, plus = parse_dim(arr.below)
            limit = (dims or {})[name] + plus
            if values.max() >= limit:
                raise SchemaError(f"{where}: array {path} holds {values.max()}, but {arr.below} = {limit} bounds it "
                                  f"({name} from the group's arrays and attributes)")
        if arr.indexes:
            _check_local_index(path, arr, arrays, where)


def _check_local_index(path: str, arr: ArraySpec, arrays: Mapping[str, np.ndarray], where: str) -> None:
    """Each value of sample i is -1 (if allowed) or < the number of rows sample i owns in `indexes`."""
    values = arrays[path]
    own = np.asarray(arrays[arr.offsets])
    target = np.asarray(arrays[arr.indexes])
    sample = np.repeat(np.arange(len(own) - 1), np.diff(own))
    limit = np.diff(target)[sample]
    allow_missing = arr.value_range is not None and arr.value_range[0] == -1
    low = -1 if allow_missing else 0
    bad = (values < low) | (values >= limit)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        raise SchemaError(
            f"{where}: array {path}[{first}] = {values[first]} in sample {sample[first]}, "
            f"which owns {limit[first]} rows of {arr.indexes} (valid: {low}..{limit[first] - 1})"
        )
