"""Pickle-free storage of a stage's outputs: a tree of dicts, lists, tuples and dataclasses whose leaves
are numpy arrays or JSON scalars, written as one `.npz` archive.

Typed outputs are stored generically, field by field: a dataclass instance becomes its class's name
(`module:qualname`) plus its fields. Only the types of an explicit list are written and rebuilt (a
graph's `stored_types`: the project's own stage-output types), looked up by that name in the list and
never by importing or walking a module, so a stored file cannot make the reader import anything, nor
make it build any other class. A rebuilt instance skips `__post_init__` (the stage that made it
validated it); instead each field is checked against its declared type, one level deep (an array
where an array is declared, a tuple of arrays where one is), so a tampered file is refused as one
`DataFileError` rather than reaching a stage as a value of the wrong kind.

The archive holds `__tree__.npy` (the tree as UTF-8 JSON in a uint8 array, with each array replaced by
a reference) and one member per array: `<n>.blosc` (Blosc-compressed, the default) or `<n>.npy` (raw,
with `compress=False`, for empty arrays, and in every archive written before compression: those read
as ever), see `members.py`; `numpy.load(path)` can open an uncompressed one. Members carry a fixed
timestamp and Blosc is deterministic, so equal outputs give byte-identical files: a resumed run can be
compared with an uninterrupted one byte for byte. Object arrays are refused because reading them needs pickle.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import types as pytypes
import typing
import zipfile
from collections.abc import Collection, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError, StageError
from superflow.pipeline.dag.members import member_name, read_member, stored_name, write_member

TREE_MEMBER = "__tree__.npy"
_ARRAY_TAG = "__ndarray__"
_SCALAR_TAG = "__npscalar__"
_TUPLE_TAG = "__tuple__"
_DATACLASS_TAG = "__dataclass__"
_FIELDS = "fields"
_TAGS = frozenset({_ARRAY_TAG, _SCALAR_TAG, _TUPLE_TAG, _DATACLASS_TAG})
MAX_DEPTH = 64  # nesting a stage's outputs never comes near (a stored tree is ~6 levels deep)


class TreeError(ValueError):
    """A stored tree that `encode_tree` cannot have written (raised as DataFileError by `read_tree`)."""


def type_name(kind: type) -> str:
    """The name a dataclass type is stored under: `module:qualname`."""
    return f"{kind.__module__}:{kind.__qualname__}"


def type_table(types: Collection[type]) -> dict[str, type]:
    """Stored name -> type for an explicit list of dataclass types (StageError for anything else)."""
    table: dict[str, type] = {}
    for kind in types:
        if not (isinstance(kind, type) and dataclasses.is_dataclass(kind)):
            raise StageError(f"stored types must be dataclass types, got {kind!r}")
        table[type_name(kind)] = kind
    return table


def encode_tree(tree: Any, types: Collection[type] = ()) -> tuple[bytes, list[np.ndarray]]:
    """Split `tree` into its JSON skeleton and its arrays (in the order they are referenced); a
    dataclass instance must be of one of `types`."""
    arrays: list[np.ndarray] = []
    known = type_table(types)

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
            name = type_name(type(node))
            if known.get(name) is not type(node):
                raise StageError(f"output {where} is a {name}, which is not among the graph's stored types; add "
                                 "it to the layout's stored types (every dataclass a stage stores is listed there)")
            fields = {f.name: walk(getattr(node, f.name), f"{where}.{f.name}") for f in dataclasses.fields(node)}
            return {_DATACLASS_TAG: name, _FIELDS: fields}
        if isinstance(node, tuple):
            return {_TUPLE_TAG: [walk(v, f"{where}[{i}]") for i, v in enumerate(node)]}
        if isinstance(node, list):
            return [walk(v, f"{where}[{i}]") for i, v in enumerate(node)]
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        raise StageError(f"output {where} is a {type(node).__name__}; store dataclasses, dicts, lists, tuples, numpy arrays and JSON scalars only")

    skeleton = walk(tree, "outputs")
    return json.dumps(skeleton, separators=(",", ":")).encode("utf-8"), arrays


def decode_tree(skeleton: bytes, arrays: list[np.ndarray], types: Collection[type] = ()) -> Any:
    """Inverse of `encode_tree` (TreeError for a skeleton it cannot have written)."""
    return _decode(_parse(skeleton), dict(enumerate(arrays)), type_table(types))


def _parse(skeleton: bytes) -> Any:
    try:
        return json.loads(skeleton.decode("utf-8"))
    except RecursionError:
        raise TreeError("its tree nests deeper than any stored output") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise TreeError(f"its tree is not JSON ({exc})") from None


def _decode(tree: Any, arrays: Mapping[int, np.ndarray], known: Mapping[str, type]) -> Any:
    def walk(node: Any, depth: int) -> Any:
        if depth > MAX_DEPTH:
            raise TreeError(f"its tree nests deeper than {MAX_DEPTH} levels")
        if isinstance(node, list):
            return [walk(v, depth + 1) for v in node]
        if not isinstance(node, dict):
            return node
        if _ARRAY_TAG in node or _SCALAR_TAG in node:
            return _array(node, arrays)
        if _TUPLE_TAG in node:
            items = node[_TUPLE_TAG]
            if len(node) != 1 or not isinstance(items, list):
                raise TreeError(f"a tuple node holds {_short(node)}")
            return tuple(walk(v, depth + 1) for v in items)
        if _DATACLASS_TAG in node:
            if set(node) != {_DATACLASS_TAG, _FIELDS} or not isinstance(node[_FIELDS], dict):
                raise TreeError(f"a dataclass node has the keys {sorted(node)}, not {[_DATACLASS_TAG, _FIELDS]}")
            return _rebuild(node[_DATACLASS_TAG], {k: walk(v, depth + 1) for k, v in node[_FIELDS].items()}, known)
        return {k: walk(v, depth + 1) for k, v in node.items()}

    return walk(tree, 0)


def _array(node: dict[str, Any], arrays: Mapping[int, np.ndarray]) -> Any:
    ref = node.get(_ARRAY_TAG, node.get(_SCALAR_TAG))
    if len(node) != 1 or not _is_ref(ref) or ref not in arrays:
        raise TreeError(f"an array reference is {_short(node)}, not one of the archive's members")
    return arrays[ref] if _ARRAY_TAG in node else arrays[ref][()]


def _is_ref(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _rebuild(name: Any, fields: dict[str, Any], known: Mapping[str, type]) -> Any:
    kind = known.get(name) if isinstance(name, str) else None
    if kind is None:
        raise TreeError(f"it names the type {_short(name)}, which is not one of the {len(known)} stage-output "
                        "types this code stores (written by other code, or tampered with)")
    hints = _field_hints(kind)
    if set(fields) != set(hints):
        raise TreeError(f"its {kind.__qualname__} has fields {sorted(fields)}, this code declares {sorted(hints)}")
    for field_name, value in fields.items():
        if not _fits(value, hints[field_name]):
            raise TreeError(f"its {kind.__qualname__}.{field_name} is a {type(value).__name__}, which does not fit "
                            f"the declared {_hint_text(hints[field_name])}")
    obj = object.__new__(kind)
    for field_name, value in fields.items():
        object.__setattr__(obj, field_name, value)
    return obj


@functools.lru_cache(maxsize=None)
def _field_hints(kind: type) -> dict[str, Any]:
    """Each field's declared type (resolved once per type; what cannot be resolved is not checked)."""
    try:
        resolved = typing.get_type_hints(kind)
    except Exception:  # noqa: BLE001 - a hint only importable for type checking: leave the fields unchecked
        resolved = {}
    return {f.name: resolved.get(f.name, Any) for f in dataclasses.fields(kind)}


_SCALARS: dict[Any, tuple[type, ...]] = {
    int: (int, np.integer), float: (float, int, np.floating, np.integer), bool: (bool, np.bool_), str: (str,),
}


def _fits(value: Any, hint: Any) -> bool:
    """Whether `value` has the kind `hint` declares, one level deep (containers' items, not their items')."""
    if hint is Any or hint is typing.Any:
        return True
    if hint is None or hint is type(None):
        return value is None
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, pytypes.UnionType):
        return any(_fits(value, arg) for arg in args)
    if hint in _SCALARS:
        return isinstance(value, _SCALARS[hint])
    if origin is None:
        return isinstance(value, hint) if isinstance(hint, type) else True
    container = {Mapping: dict, Collection: (list, tuple), Sequence: (list, tuple)}.get(origin, origin)
    if not isinstance(container, (type, tuple)) or not isinstance(value, container):
        return False
    if origin is tuple and args:
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        return len(value) == len(args) and all(_fits(v, a) for v, a in zip(value, args))
    if isinstance(value, dict) and len(args) == 2:
        return all(_fits(k, args[0]) and _fits(v, args[1]) for k, v in value.items())
    if isinstance(value, (list, tuple)) and len(args) == 1:
        return all(_fits(v, args[0]) for v in value)
    return True


def _hint_text(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def write_tree(handle: Any, tree: Any, *, compress: bool = True, types: Collection[type] = ()) -> None:
    """Write `tree` as an npz archive to the open binary file `handle` (its dataclasses of `types` only);
    its arrays Blosc-compressed when `compress`, raw otherwise (`members.py`)."""
    skeleton, arrays = encode_tree(tree, types)
    with zipfile.ZipFile(handle, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        write_member(archive, TREE_MEMBER, np.frombuffer(skeleton, dtype=np.uint8))
        for i, array in enumerate(arrays):
            write_member(archive, member_name(i, array, compress), array)


def read_tree(path: Path, keys: Collection[str] | None = None, *, types: Collection[type] = ()) -> Any:
    """Read an archive written by `write_tree` (only the top-level `keys` of a dict tree, when given:
    the other members are not read), rebuilding dataclasses of `types` only. Raises DataFileError when
    it is truncated, corrupt, or holds a tree `write_tree` cannot have written (one line, no traceback).

    A large raw member is mapped copy-on-write rather than copied (its pages come from the page cache
    when touched, and writing to the array changes only this process's copy); a Blosc one is read whole
    and decompressed. Either way its zip CRC-32 is checked, so a damaged file never decodes to wrong values.
    """
    try:
        with zipfile.ZipFile(path) as archive, open(path, "rb") as raw:
            tree = _parse(read_member(archive, raw, path, TREE_MEMBER).tobytes())
            if keys is not None and isinstance(tree, dict):
                missing = sorted(set(keys) - set(tree))
                if missing:
                    raise KeyError(f"outputs {missing} not in the archive")
                tree = {k: tree[k] for k in keys}
            wanted = sorted(set(_array_refs(tree, 0)))
            arrays = {i: read_member(archive, raw, path, stored_name(archive, i)) for i in wanted}
        return _decode(tree, arrays, type_table(types))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as exc:  # TreeError is a ValueError
        raise DataFileError(f"stage output {path} is unreadable ({exc})") from None


def _array_refs(node: Any, depth: int) -> Iterator[int]:
    """The member numbers the tree references (only well-formed references: `_decode` refuses the rest)."""
    if depth > MAX_DEPTH:
        raise TreeError(f"its tree nests deeper than {MAX_DEPTH} levels")
    if isinstance(node, dict):
        if len(node) == 1 and (_ARRAY_TAG in node or _SCALAR_TAG in node):
            ref = next(iter(node.values()))
            if _is_ref(ref):
                yield ref
            return
        for value in node.values():
            yield from _array_refs(value, depth + 1)
    elif isinstance(node, list):
        for value in node:
            yield from _array_refs(value, depth + 1)
