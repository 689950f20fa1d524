"""Three-layer configuration: frozen dataclasses with defaults in code, one optional YAML file, and
`key=value` overrides (dotted keys reach into nested dataclasses).

Rules, checked when the config is resolved rather than when a value is first used:
- an unknown key (in the YAML file or an override) raises `ConfigError` naming it and listing the
  valid keys at that level;
- a value of the wrong type raises `ConfigError` naming the key, the expected type and the value;
- a float must be finite: NaN and +-inf (in YAML `.nan`, `.inf`; as overrides `nan`, `inf`) are
  refused for every float key, unless its field declares `metadata={ALLOW_NONFINITE: True}`;
  ranges (`> 0`, ...) are each config class's `__post_init__`, so they hold at read time too;
- override values are strings parsed by the field's type: `int`, `float`, `bool` (true/false, yes/no,
  on/off, 1/0), `str`, `pathlib.Path`, `Literal[...]`, `Optional[X]` (`null`, `none` or `~` give
  None), and `tuple[...]`/`list[...]` written `[a, b]` or `a,b` (no quoting: items cannot hold commas);
- a union of several types (`bool | Literal["auto"]`) tries its members in the order written and takes
  the first that accepts the value (so `true` is the bool and `auto` the literal).

It lives in `schemas` because the resolved config saved beside every output is part of the declared
contract, and because both halves need it: the pipeline and the trainer import `schemas`, never each
other.

Example::

    cfg = resolve_config(PipelineConfig, "prep.yaml", ["superpixels.n_segments=150", "limit=8"])
    save_resolved_config(cfg, out_dir / "config.yaml")
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar, Union

import yaml

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ConfigError
from superflow.schemas.yaml_file import load_yaml

T = TypeVar("T")

_TRUE = frozenset({"true", "yes", "on", "1"})
_FALSE = frozenset({"false", "no", "off", "0"})
_NONE = frozenset({"null", "none", "~"})
# Field metadata key: this float field accepts NaN and +-inf (no field does today).
ALLOW_NONFINITE = "allow_nonfinite"


def resolve_config(cls: type[T], yaml_path: str | Path | None = None, overrides: Sequence[str] = ()) -> T:
    """Build `cls` from its defaults, then the YAML file (if any), then `key=value` overrides in order.

    Raises ConfigError for an unreadable file, unknown keys, wrong types and unparsable overrides.
    """
    _require_dataclass_type(cls, "resolve_config")
    data: dict[str, Any] = {}
    if yaml_path is not None:
        data = _load_yaml(Path(yaml_path))
    for override in overrides:
        key, text = _split_override(override)
        _set_override(cls, data, key, text)
    return config_from_dict(cls, data)


def config_from_dict(cls: type[T], data: Mapping[str, Any], *, prefix: str = "") -> T:
    """Build `cls` from a (nested) mapping such as a parsed YAML file; missing keys keep their defaults.

    `prefix` is the dotted path of `cls` inside an outer config, used only in error messages.
    """
    _require_dataclass_type(cls, "config_from_dict")
    if not isinstance(data, Mapping):
        raise ConfigError(f"{_where(prefix)} must be a mapping of keys to values, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(f"unknown config key {_dotted(prefix, str(unknown[0]))!r}; valid keys here: {_list(fields)}")
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key = _dotted(prefix, name)
        if name in data:
            finite = not field.metadata.get(ALLOW_NONFINITE, False)
            kwargs[name] = _coerce(_over_field_default(field, data[name]), hints[name], key, finite=finite)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigError(f"config key {key!r} is required and has no default; set it in the YAML file or as {key}=...")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid config {_where(prefix)}: {exc}") from exc


def _over_field_default(field: dataclasses.Field[Any], value: Any) -> Any:
    """A partial mapping for a nested dataclass field, laid over that field's own default instance.

    Why: `features.teacher.input_size=...` must keep `FeaturesConfig.teacher`'s default name ("demo"),
    not fall back to `TeacherConfig`'s class default; only the keys given may change.
    """
    if field.default is not dataclasses.MISSING:
        default = field.default
    elif field.default_factory is not dataclasses.MISSING:
        default = field.default_factory()
    else:
        return value
    if not isinstance(value, Mapping) or not dataclasses.is_dataclass(default) or isinstance(default, type):
        return value
    return _deep_merge(config_to_dict(default), value)


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A plain nested dict of `cfg` (tuples become lists, Paths strings), ready for YAML or JSON."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise ConfigError(f"config_to_dict expects a dataclass instance, got {type(cfg).__name__}")
    return {f.name: _plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}


def save_resolved_config(cfg: Any, path: str | Path) -> Path:
    """Write `cfg` as YAML to `path` atomically (temporary file, then rename); returns the path.

    Reading the file back with `resolve_config(type(cfg), path)` gives an equal config.
    """
    path = Path(path)
    text = yaml.safe_dump(config_to_dict(cfg), sort_keys=False, default_flow_style=False)
    # A plain open (not mkstemp, which makes 0600 files) gives the permissions every other output
    # gets from the umask.
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def config_keys(cls: type) -> tuple[str, ...]:
    """Every dotted leaf key of the config class `cls`, in declaration order (for help texts)."""
    _require_dataclass_type(cls, "config_keys")
    hints = typing.get_type_hints(cls)
    keys: list[str] = []
    for f in dataclasses.fields(cls):
        if _is_dataclass_type(hints[f.name]):
            keys.extend(f"{f.name}.{sub}" for sub in config_keys(hints[f.name]))
        else:
            keys.append(f.name)
    return tuple(keys)


# --- YAML file and overrides -------------------------------------------------------------------


def _load_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file {path}: {exc}") from exc
    loaded = load_yaml(text, where=f"config file {path}")  # a repeated key is refused, not "last one wins"
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"config file {path} must hold a mapping of keys to values, got {type(loaded).__name__}")
    return loaded


def _split_override(override: str) -> tuple[str, str]:
    key, sep, text = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {override!r} is not of the form key=value (for example limit=8)")
    return key, text.strip()


def _set_override(cls: type, data: dict[str, Any], key: str, text: str) -> None:
    """Parse `text` by the type of the field at dotted `key` and store it in the nested `data`."""
    parts = key.split(".")
    node, node_cls = data, cls
    for depth, part in enumerate(parts):
        hints = typing.get_type_hints(node_cls)
        names = [f.name for f in dataclasses.fields(node_cls) if f.init]
        here = ".".join(parts[: depth + 1])
        if part not in names:
            raise ConfigError(f"unknown config key {here!r}; valid keys here: {_list(names)}")
        hint = hints[part]
        if depth == len(parts) - 1:
            if _is_dataclass_type(hint):
                raise ConfigError(f"config key {here!r} is a section; set its fields instead: {_list(config_keys(hint))}")
            node[part] = _parse_text(text, hint, here)
            return
        if _is_optional(hint) and _is_dataclass_type(_strip_none(hint)):
            hint = _strip_none(hint)  # an optional section (default None): setting a field creates it
        if not _is_dataclass_type(hint):
            raise ConfigError(f"config key {here!r} is a value, not a section, so {key!r} does not exist")
        child = node.get(part)
        if not isinstance(child, dict):
            child = {}
            node[part] = child
        node, node_cls = child, hint


def _parse_text(text: str, hint: Any, key: str) -> Any:
    """Turn the override string `text` into a value of type `hint` (then checked by `_coerce`)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if _is_optional(hint):
        if text.lower() in _NONE:
            return None
        return _parse_text(text, _strip_none(hint), key)
    if _is_union(hint):
        return _first_member(lambda member, where: _parse_text(text, member, where), args, text, key)
    if hint is bool:
        lowered = text.lower()
        if lowered in _TRUE or lowered in _FALSE:
            return lowered in _TRUE
        raise ConfigError(f"config key {key!r} expects a bool (true/false), got {text!r}")
    if hint is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"config key {key!r} expects an int, got {text!r}") from None
    if hint is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"config key {key!r} expects a float, got {text!r}") from None
    if hint is str or hint is Path:
        return text
    if origin is Literal:
        for choice in args:
            if str(choice) == text:
                return choice
        raise ConfigError(f"config key {key!r} must be one of {_list(args)}, got {text!r}")
    if origin in (tuple, list):
        items = _split_items(text)
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(items) != len(args):
                raise ConfigError(f"config key {key!r} expects {len(args)} items ({_type_name(hint)}), got {len(items)}: {text!r}")
            return [_parse_text(item, arg, f"{key}[{i}]") for i, (item, arg) in enumerate(zip(items, args))]
        item_hint = args[0] if args else str
        return [_parse_text(item, item_hint, f"{key}[{i}]") for i, item in enumerate(items)]
    raise ConfigError(f"config key {key!r} has a type ({hint!r}) that overrides cannot set; set it in the YAML file")


def _split_items(text: str) -> list[str]:
    inner = text[1:-1] if text.startswith("[") and text.endswith("]") else text
    return [item.strip() for item in inner.split(",")] if inner.strip() else []


# --- type checking -----------------------------------------------------------------------------


def _coerce(value: Any, hint: Any, key: str, *, finite: bool = True) -> Any:
    """Check `value` against `hint`, converting only where lossless (int to float, list to tuple).

    With `finite`, a float (also inside a tuple, list or dict) must not be NaN or +-inf.
    """
    if hint is Any:
        return value
    if _is_optional(hint):
        return None if value is None else _coerce(value, _strip_none(hint), key, finite=finite)
    if _is_union(hint):
        return _first_member(lambda member, where: _coerce(value, member, where, finite=finite), typing.get_args(hint), value, key)
    if _is_dataclass_type(hint):
        if isinstance(value, hint):
            return value
        return config_from_dict(hint, value, prefix=key)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if finite and not math.isfinite(value):
                raise ConfigError(f"config key {key!r} must be a finite number, got {value!r}; "
                                  "NaN and infinity are refused (a typo, or a value copied from a diverged run?)")
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
    elif hint is Path:
        if isinstance(value, (str, Path)):
            return Path(value)
    elif origin is Literal:
        if value in args:
            return value
        raise ConfigError(f"config key {key!r} must be one of {_list(args)}, got {value!r}")
    elif origin in (tuple, list):
        if isinstance(value, (list, tuple)):
            return _coerce_sequence(value, origin, args, key, finite=finite)
    elif origin is dict:
        if isinstance(value, Mapping):
            key_hint, value_hint = args or (str, Any)
            return {_coerce(k, key_hint, f"{key}.<key>", finite=finite): _coerce(v, value_hint, f"{key}.{k}", finite=finite)
                    for k, v in value.items()}
    else:
        raise ConfigError(f"config key {key!r} has an unsupported type {hint!r}; use int, float, bool, str, Path, Literal, Optional, tuple, list or dict")
    raise ConfigError(f"config key {key!r} expects {_type_name(hint)}, got {value!r} ({type(value).__name__})")


def _coerce_sequence(value: Sequence[Any], origin: Any, args: tuple[Any, ...], key: str, *, finite: bool) -> Any:
    if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
        if len(value) != len(args):
            raise ConfigError(f"config key {key!r} expects {len(args)} items ({_type_name(origin[args])}), got {len(value)}: {list(value)!r}")
        return tuple(_coerce(v, a, f"{key}[{i}]", finite=finite) for i, (v, a) in enumerate(zip(value, args)))
    item_hint = args[0] if args else Any
    items = [_coerce(v, item_hint, f"{key}[{i}]", finite=finite) for i, v in enumerate(value)]
    return tuple(items) if origin is tuple else items


def _is_optional(hint: Any) -> bool:
    return typing.get_origin(hint) in (Union, types.UnionType) and type(None) in typing.get_args(hint)


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (Union, types.UnionType)


def _strip_none(hint: Any) -> Any:
    rest = tuple(a for a in typing.get_args(hint) if a is not type(None))
    return rest[0] if len(rest) == 1 else Union[rest]  # noqa: UP007 (a runtime union of several members)


def _first_member(convert: Any, members: tuple[Any, ...], value: Any, key: str) -> Any:
    """`convert(member, key)` for the first union member that accepts the value; else one error
    listing every member."""
    for member in members:
        if _is_dataclass_type(member):
            raise ConfigError(f"config key {key!r}: a union may not hold a dataclass section ({member.__name__})")
        try:
            return convert(member, key)
        except ConfigError:
            continue
    names = " or ".join(_type_name(m) for m in members)
    raise ConfigError(f"config key {key!r} expects {names}, got {value!r}")


def _is_dataclass_type(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _require_dataclass_type(cls: Any, who: str) -> None:
    if not _is_dataclass_type(cls):
        raise ConfigError(f"{who} expects a dataclass type, got {cls!r}")


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return config_to_dict(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    return value


def _type_name(hint: Any) -> str:
    if _is_union(hint) and not _is_optional(hint):
        return " | ".join(_type_name(member) for member in typing.get_args(hint))
    return hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")


def _dotted(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _where(prefix: str) -> str:
    return f"section {prefix!r}" if prefix else "the config"


def _list(names: Any) -> str:
    return ", ".join(str(n) for n in names)


def config_reference(cfg: Any, prefix: str = "") -> list[tuple[str, str, str]]:
    """(dotted key, type, default) for every leaf of the config instance `cfg`, in declaration order."""
    hints = typing.get_type_hints(type(cfg))
    rows: list[tuple[str, str, str]] = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        key = _dotted(prefix, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            rows.extend(config_reference(value, key))
        elif value is None and _is_optional(hints[f.name]) and _is_dataclass_type(_strip_none(hints[f.name])):
            rows.extend(_optional_reference(_strip_none(hints[f.name]), key))
        else:
            rows.append((key, _type_name(hints[f.name]), repr(_plain(value))))
    return rows


def _optional_reference(cls: type, prefix: str) -> list[tuple[str, str, str]]:
    """Rows of an optional sub-config that is None by default: setting any of its keys enables it."""
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = repr(_plain(f.default))
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = repr(_plain(f.default_factory()))  # type: ignore[misc]
        else:
            default = "required"
        rows.append((_dotted(prefix, f.name), _type_name(hints[f.name]), f"{default} (section off by default)"))
    return rows
