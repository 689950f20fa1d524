"""YAML the one way the project reads it: safe (plain values only, no Python objects) and strict about
repeated keys, which plain YAML loaders accept silently (the last one wins, so a typo'd second
`optim:` section would quietly replace the first). The config layer (`config.py`) and the pipeline's
label configs read every YAML file through `load_yaml`.
"""

from __future__ import annotations

from typing import Any

import yaml

from superflow.schemas.errors import ConfigError


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe YAML loader that refuses a mapping repeating a key."""


class _DuplicateKey(Exception):
    """A mapping repeats a key (turned into a ConfigError naming the file by `load_yaml`)."""


def _mapping_without_duplicates(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            repeated = key in seen
        except TypeError:  # an unhashable key: the mapping constructor refuses it with its own message
            continue
        if repeated:
            raise _DuplicateKey(f"key {key!r} appears twice (lines {seen[key] + 1} and "
                                f"{key_node.start_mark.line + 1}); keep one")
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def load_yaml(text: str, *, where: str) -> Any:
    """The value of the YAML document `text`; `where` names it in messages ("config file prep.yaml").

    Raises:
        ConfigError: `text` is not YAML, or a mapping in it repeats a key (naming the key and both lines).
    """
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        raise ConfigError(f"{where} is not valid YAML: {e}") from e
    except _DuplicateKey as e:
        raise ConfigError(f"{where}: {e}") from None
    except RecursionError:
        raise ConfigError(f"{where} nests too deeply to be a config (thousands of levels); is it the right file?") from None
