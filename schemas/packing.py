"""Pack per-sample arrays into the flat arrays of a `GroupSpec`, and split them back, from the declaration.

A group stores variable-length data concatenated over its samples with an int64 offsets array per
sub-group, and per-sample data (such as `calib/`) as one row per sample. Writers build one mapping per
sample instead and call `pack_group`; nothing here names an array, so every spec gets the same packer:

* an array with `offsets` takes the sample's rows: shape (rows, *tail), tail = the declared shape after
  its first dim;
* an array whose first dim is the sample dim (the X of the offsets arrays' "X+1") takes the sample's one
  entry: shape = the declared shape without that first dim;
* offsets arrays are computed from the row counts and are never passed in; one with `equal_to` is a copy
  of the array it equals, after checking that every sample's counts agree.

`GroupContent` is what a producer hands to a writer: a packed group, its spec id, where it goes and its
attributes (the pipeline's write stages return one; the run's sink passes it to `write_group`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from superflow.schemas.errors import SchemaError
from superflow.schemas.spec import ArraySpec, GroupSpec, format_shape, parse_dim


@dataclass(frozen=True)
class GroupContent:
    """A group ready to be written: its schema id, its path under the output root, its packed arrays
    ("subgroup/name" -> array, as `pack_group` returns them) and its attributes."""

    spec_id: str
    path: str
    arrays: dict[str, np.ndarray]
    attrs: dict[str, Any]


def pack_group(
    spec: GroupSpec,
    samples: Sequence[Mapping[str, np.ndarray]],
    *,
    dims: Mapping[str, int] | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of `spec` for `write_group`, in declaration order, packed from one mapping per sample.

    Args:
        spec: the group declaration.
        samples: per sample, "subgroup/name" -> that sample's array for every non-offsets array of
            `spec` (rows for an array with offsets, the single entry for a per-sample array). Values
            are cast to the declared dtype and reshaped to the declared trailing dims.
        dims: sizes of symbolic trailing dims (e.g. {"E": 64}); needed where no sample gives one (no
            samples, or no rows). A dim the data also gives must agree with it.
    Returns:
        "subgroup/name" -> array for every array of `spec`, offsets included (int64, (S+1,)).
    Raises:
        SchemaError: a missing or unknown key (naming it and the sample), an array that does not fit its
            declared trailing dims, row counts that disagree within a sample or break an `equal_to`.
    """
    sample_dim = _sample_dim(spec)
    offsets_paths = spec.offsets_paths()
    bound: dict[str, int] = dict(dims or {})
    declared = {d.name for d in spec.dims}
    unknown_dims = sorted(set(bound) - declared)
    if unknown_dims:
        raise SchemaError(f"pack_group {spec.id}: dims {unknown_dims} are not declared; known: {sorted(declared)}")
    wanted = [(path, arr) for path, arr in spec.arrays() if path not in offsets_paths]
    _check_keys(spec, samples, {path for path, _ in wanted}, set(offsets_paths))
    for path, arr in wanted:
        if not arr.offsets and parse_dim(arr.shape[0]) != (sample_dim, 0):
            raise SchemaError(
                f"pack_group {spec.id}: array {path} {format_shape(arr.shape)} has no offsets and its "
                f"first dim is not the sample dim {sample_dim!r}, so it cannot be packed per sample"
            )
    parts: dict[str, list[np.ndarray]] = {path: [] for path, _ in wanted}
    for index, sample in enumerate(samples):
        for path, arr in wanted:
            parts[path].append(_fit(path, arr, sample[path], index, bound, rows=bool(arr.offsets)))
    out: dict[str, np.ndarray] = {}
    for path, arr in wanted:
        tail = _tail(path, arr, bound, None, None)
        if parts[path]:
            out[path] = np.concatenate(parts[path]) if arr.offsets else np.stack(parts[path])
        else:
            out[path] = np.empty((0, *tail), dtype=arr.dtype)
    counts = _counts(spec, parts, len(samples))
    for path in offsets_paths:
        out[path] = np.concatenate([[0], np.cumsum(counts[path], dtype=np.int64)]).astype(np.int64)
    return {path: out[path] for path, _ in spec.arrays()}


def split_group(spec: GroupSpec, arrays: Mapping[str, np.ndarray]) -> list[dict[str, np.ndarray]]:
    """The inverse of `pack_group`: one mapping per sample of every non-offsets array of `spec`.

    Rows are views into `arrays` (sliced by each array's offsets); per-sample arrays give row i.
    """
    offsets_paths = spec.offsets_paths()
    if not offsets_paths:
        raise SchemaError(f"split_group {spec.id}: the spec declares no offsets array, so it has no samples")
    num_samples = len(arrays[offsets_paths[0]]) - 1
    samples: list[dict[str, np.ndarray]] = [{} for _ in range(num_samples)]
    for path, arr in spec.arrays():
        if path in offsets_paths:
            continue
        for i, sample in enumerate(samples):
            if arr.offsets:
                o = arrays[arr.offsets]
                sample[path] = arrays[path][int(o[i]) : int(o[i + 1])]
            else:
                sample[path] = arrays[path][i]
    return samples


def _sample_dim(spec: GroupSpec) -> str:
    """The dim that counts samples: the X of every offsets array's (X+1,) shape."""
    names = {parse_dim(spec.array(p).shape[0])[0] for p in spec.offsets_paths()}
    if len(names) != 1 or None in names:
        raise SchemaError(
            f"pack_group {spec.id}: cannot tell the sample dim: offsets arrays give {sorted(map(str, names))} "
            "(need exactly one)"
        )
    return str(names.pop())


def _check_keys(
    spec: GroupSpec, samples: Sequence[Mapping[str, np.ndarray]], wanted: set[str], offsets: set[str]
) -> None:
    for index, sample in enumerate(samples):
        for key in sample:
            if key in offsets:
                raise SchemaError(
                    f"pack_group {spec.id}: sample {index} gives {key!r}, an offsets array; offsets are "
                    "computed from the row counts, leave it out"
                )
            if key not in wanted:
                raise SchemaError(
                    f"pack_group {spec.id}: sample {index} gives unknown key {key!r}; "
                    f"declared: {sorted(wanted)}"
                )
        missing = sorted(wanted - set(sample))
        if missing:
            raise SchemaError(f"pack_group {spec.id}: sample {index} lacks array(s) {missing}")


def _tail(
    path: str, arr: ArraySpec, bound: Mapping[str, int], probe: np.ndarray | None, index: int | None,
    given: tuple[int, ...] = (),
) -> tuple[int, ...]:
    """The declared trailing dims as sizes: literals; a symbol from a full-rank `probe` (the value as
    rows), else as bound. `given` is the value's own shape, for the message."""
    sizes: list[int] = []
    full_rank = probe is not None and probe.ndim == len(arr.shape)
    for axis, dim in enumerate(arr.shape[1:], start=1):
        name, plus = parse_dim(dim)
        if name is None:
            sizes.append(plus)
        elif full_rank:
            sizes.append(int(probe.shape[axis]))  # type: ignore[union-attr]
        elif name in bound:
            sizes.append(bound[name] + plus)
        else:
            where = f"sample {index} gives shape {given}" if probe is not None else "there are no samples"
            raise SchemaError(
                f"array {path} {format_shape(arr.shape)}: cannot tell dim {dim!r} ({where}); "
                f"pass dims={{{name!r}: ...}} to pack_group"
            )
    return tuple(sizes)


def _fit(
    path: str, arr: ArraySpec, value: np.ndarray, index: int, bound: dict[str, int], *, rows: bool
) -> np.ndarray:
    """One sample's value cast to the declared dtype and shaped (rows, *tail) or (*tail); binds symbols.

    A value of the array's full rank must have the declared trailing dims as they are; any other value
    is reshaped to them (so a flat (16,) pose fills a (4, 4) entry, but a (6, 2) block never becomes
    (4, 3)).
    """
    data = np.asarray(value, dtype=arr.dtype)
    probe = data if rows else data[np.newaxis]  # a per-sample entry has the rank of one row of the array
    tail = _tail(path, arr, bound, probe, index, data.shape)
    declared = f"{'(rows, ' if rows else '('}{', '.join(map(str, tail))})"
    full_rank = probe.ndim == len(arr.shape)
    try:
        if full_rank and probe.shape[1:] != tail:
            raise ValueError
        fitted = data.reshape(-1, *tail) if rows else data.reshape(tail)
    except ValueError:
        raise SchemaError(
            f"array {path} {format_shape(arr.shape)}: sample {index} gives shape {data.shape}, which does not "
            f"fit {declared}"
        ) from None
    for dim, size in zip(arr.shape[1:], tail, strict=True):
        name, plus = parse_dim(dim)
        if name is not None and bound.setdefault(name, size - plus) != size - plus:
            raise SchemaError(
                f"array {path}: sample {index} gives {name}={size - plus}, but {name}={bound[name]} "
                "is already bound (by dims= or an earlier sample or array)"
            )
    return fitted


def _counts(spec: GroupSpec, parts: Mapping[str, list[np.ndarray]], num_samples: int) -> dict[str, np.ndarray]:
    """Rows per sample for every offsets array; the arrays that share one must agree, and so must an
    `equal_to` pair."""
    counts: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}
    for path, arr in spec.arrays():
        if not arr.offsets:
            continue
        rows = np.array([len(p) for p in parts[path]], dtype=np.int64).reshape(num_samples)
        if arr.offsets not in counts:
            counts[arr.offsets], source[arr.offsets] = rows, path
            continue
        _agree(counts[arr.offsets], rows, source[arr.offsets], path, spec.id)
    for path in spec.offsets_paths():
        other = spec.array(path).equal_to
        if other:
            _agree(counts[other], counts[path], source[other], source[path], spec.id, f"{path} equal_to {other}")
    return counts


def _agree(a: np.ndarray, b: np.ndarray, path_a: str, path_b: str, spec_id: str, why: str = "") -> None:
    bad = np.flatnonzero(a != b)
    if bad.size:
        i = int(bad[0])
        reason = f" ({why})" if why else " (they share one offsets array)"
        raise SchemaError(
            f"pack_group {spec_id}: sample {i} gives {a[i]} rows of {path_a} but {b[i]} rows of {path_b}; "
            f"they must agree{reason}"
        )
