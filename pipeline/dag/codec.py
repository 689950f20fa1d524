"""Pickle-free storage of a stage's outputs: a tree of dicts, lists, tuples and dataclasses whose leaves
are numpy arrays or JSON scalars, written as one `.npz` archive.

Typed outputs are stored generically, field by field: a dataclass instance becomes its class's import
path plus its fields, and is rebuilt from them on reading without running `__post_init__` (the stage
that made it validated it). Reading imports no module but those of the `superflow.` packages: a type
defined elsewhere must have been imported already (by the stage code that uses it).

The archive holds `__tree__.npy` (the tree as UTF-8 JSON in a uint8 array, with each array replaced by
a reference) and one `<n>.npy` member per array, so `numpy.load(path)` can open it too. Members carry a
fixed timestamp, so equal outputs give byte-identical files: a resumed run can be compared with an
uninterrupted one byte for byte. Object arrays are refused because reading them needs pickle.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import sys
import zipfile
import zlib
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, StageError

TREE_MEMBER = "__tree__.npy"
_ARRAY_TAG = "__ndarray__"
_SCALAR_TAG = "__npscalar__"
_TUPLE_TAG = "__tuple__"
_DATACLASS_TAG = "__dataclass__"
_TAGS = frozenset({_ARRAY_TAG, _SCALAR_TAG, _TUPLE_TAG, _DATACLASS_TAG})
_TRUSTED_PREFIX = "superflow."
MAP_MIN_BYTES = 1 << 20  # members at least this large are memory-mapped when read
_FIXED_TIME = (1980, 1, 1, 0, 0, 0)  # the earliest time a zip can hold; any constant would do


def encode_tree(tree: Any) -> tuple[bytes, list[np.ndarray]]:
    """Split `tree` into its JSON skeleton and its arrays (in the order they are referenced)."""
    arrays: list[np.ndarray] = []

    def walk(node: Any, where: str) -> Any:
        if isinstance(node, np.ndarray):
            if node.dtype.hasobject:
                raise StageError(f"output {where} is an object array, which cannot be stored without pickle; use a numeric or string dtype")
            arrays.append(node)
            return {_ARRAY_TAG: len(arrays) - 1}
        if isinstance(node, np.generic):
            arrays.append(np.asarray(node))
            return {_SCALAR_TAG: len(arrays) - 1}
        if isinstance(node, dict):
            bad = [k for k in node if not isinstance(k, str) or k in _TAGS]
            if bad:
                raise StageError(f"output {where} has a key {bad[0]!r}; dict keys must be str and not one of {sorted(_TAGS)}")
            return {k: walk(v, f"{where}.{k}") for k, v in node.items()}
        if dataclasses.is_dataclass(node) and not isinstance(node, type):
            kind = type(node)
            fields = {f.name: walk(getattr(node, f.name), f"{where}.{f.name}") for f in dataclasses.fields(node)}
            return {_DATACLASS_TAG: f"{kind.__module__}:{kind.__qualname__}", "fields": fields}
        if isinstance(node, tuple):
            return {_TUPLE_TAG: [walk(v, f"{where}[{i}]") for i, v in enumerate(node)]}
        if isinstance(node, list):
            return [walk(v, f"{where}[{i}]") for i, v in enumerate(node)]
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        raise StageError(f"output {where} is a {type(node).__name__}; store dataclasses, dicts, lists, tuples, numpy arrays and JSON scalars only")

    skeleton = walk(tree, "outputs")
    return json.dumps(skeleton, separators=(",", ":")).encode("utf-8"), arrays


def decode_tree(skeleton: bytes, arrays: list[np.ndarray]) -> Any:
    """Inverse of `encode_tree`."""
    return _decode(json.loads(skeleton.decode("utf-8")), dict(enumerate(arrays)))


def _decode(tree: Any, arrays: Mapping[int, np.ndarray]) -> Any:
    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            if len(node) == 1 and _ARRAY_TAG in node:
                return arrays[node[_ARRAY_TAG]]
            if len(node) == 1 and _SCALAR_TAG in node:
                return arrays[node[_SCALAR_TAG]][()]
            if len(node) == 1 and _TUPLE_TAG in node:
                return tuple(walk(v) for v in node[_TUPLE_TAG])
            if _DATACLASS_TAG in node:
                return _rebuild(node[_DATACLASS_TAG], {k: walk(v) for k, v in node["fields"].items()})
            return {k: walk(v) for k, v in node.items()}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    return walk(tree)


def _dataclass_type(path: str) -> type:
    module_name, _, qualname = path.partition(":")
    if module_name in sys.modules:
        node: Any = sys.modules[module_name]
    elif module_name.startswith(_TRUSTED_PREFIX):
        try:
            node = importlib.import_module(module_name)
        except ImportError:
            raise StageError(f"stored output names the type {path!r}, whose module this code does not have (it "
                             "moved or was removed); re-run the stage") from None
    else:
        raise StageError(f"stored output names the type {path!r}, outside the superflow packages and not imported "
                         "by this process; refusing to import it (import the module that defines it first)")
    for part in qualname.split("."):
        node = getattr(node, part, None)
    if not (isinstance(node, type) and dataclasses.is_dataclass(node)):
        raise StageError(f"stored output names the type {path!r}, which is not a dataclass in this code; re-run the stage")
    return node


def _rebuild(path: str, fields: dict[str, Any]) -> Any:
    kind = _dataclass_type(path)
    names = {f.name for f in dataclasses.fields(kind)}
    if set(fields) != names:
        raise StageError(f"stored {path} has fields {sorted(fields)}, this code declares {sorted(names)}; re-run the stage")
    obj = object.__new__(kind)
    for name, value in fields.items():
        object.__setattr__(obj, name, value)
    return obj


def write_tree(handle: Any, tree: Any, *, compress: bool = False) -> None:
    """Write `tree` as an npz archive to the open binary file `handle`."""
    skeleton, arrays = encode_tree(tree)
    members = [(TREE_MEMBER, np.frombuffer(skeleton, dtype=np.uint8))]
    members += [(f"{i}.npy", a) for i, a in enumerate(arrays)]
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(handle, mode="w", compression=method, allowZip64=True) as archive:
        for name, array in members:
            info = zipfile.ZipInfo(name, date_time=_FIXED_TIME)
            info.compress_type = method
            with archive.open(info, mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)


def read_tree(path: Path, keys: Collection[str] | None = None) -> Any:
    """Read an archive written by `write_tree` (only the top-level `keys` of a dict tree, when given:
    the other members are not read). Raises DataFileError when it is truncated or corrupt.

    A large uncompressed member is mapped copy-on-write rather than copied (its pages come from the
    page cache when touched, and writing to the array changes only this process's copy); its zip CRC-32
    is checked all the same, so a damaged file never decodes to wrong values.
    """
    try:
        with zipfile.ZipFile(path) as archive, open(path, "rb") as raw:
            tree = json.loads(_read_member(archive, raw, path, TREE_MEMBER).tobytes().decode("utf-8"))
            if keys is not None and isinstance(tree, dict):
                missing = sorted(set(keys) - set(tree))
                if missing:
                    raise KeyError(f"outputs {missing} not in the archive")
                tree = {k: tree[k] for k in keys}
            wanted = sorted(_array_refs(tree))
            arrays = {i: _read_member(archive, raw, path, f"{i}.npy") for i in wanted}
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise DataFileError(f"stage output {path} is unreadable ({exc}); delete it and re-run to recompute it") from exc
    return _decode(tree, arrays)


def _array_refs(node: Any) -> Iterator[int]:
    if isinstance(node, dict):
        if len(node) == 1 and (_ARRAY_TAG in node or _SCALAR_TAG in node):
            yield next(iter(node.values()))
            return
        for value in node.values():
            yield from _array_refs(value)
    elif isinstance(node, list):
        for value in node:
            yield from _array_refs(value)


def _read_member(archive: zipfile.ZipFile, raw: Any, path: Path, name: str) -> np.ndarray:
    info = archive.getinfo(name)
    if info.compress_type != zipfile.ZIP_STORED or info.file_size < MAP_MIN_BYTES:
        with archive.open(info) as member:
            return np.lib.format.read_array(member, allow_pickle=False)
    raw.seek(info.header_offset)
    local = raw.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise zipfile.BadZipFile(f"member {name}: bad local header")
    start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + int.from_bytes(local[28:30], "little")
    raw.seek(start)
    version = np.lib.format.read_magic(raw)
    if version not in ((1, 0), (2, 0)):
        with archive.open(info) as member:
            return np.lib.format.read_array(member, allow_pickle=False)
    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, fortran, dtype = reader(raw)
    if dtype.hasobject:
        raise ValueError(f"member {name} is an object array")
    offset = raw.tell()
    header_len = offset - start
    raw.seek(start)
    crc = zlib.crc32(raw.read(header_len))
    if offset - start + dtype.itemsize * int(np.prod(shape, dtype=np.int64)) != info.file_size:
        raise zipfile.BadZipFile(f"member {name}: its size does not match its header")
    array = np.memmap(path, dtype=dtype, mode="c", offset=offset, shape=shape, order="F" if fortran else "C")
    if zlib.crc32(array, crc) != info.CRC:
        raise zipfile.BadZipFile(f"member {name}: CRC-32 mismatch (the file is damaged)")
    return array
