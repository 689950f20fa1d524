"""A dataset's learning map as data: one label-config YAML per dataset (and variant), read and checked.

The form follows SemanticKITTI's `config/semantic-kitti.yaml`, the one every dataset of the paper's
domain-generalisation table copies (ScribbleKITTI, SemanticPOSS, SemanticSTF, SynLiDAR, ... ship a
yaml of this shape), reduced to what an adapter needs:

    dataset: semanticposs            # the adapter this map is for
    source: "..."                    # where the facts come from (repository and file, VERIFIED/UNVERIFIED)
    labels: {0: unlabeled, 4: person, ...}          # raw id -> name, every raw id the files may hold
    learning_map: {0: 0, 4: 1, ...}                 # raw id -> learning class 0..C (0 = ignore)
    learning_map_inv: {0: 0, 1: 4, ...}             # learning class -> the raw id predictions are written in
    class_names: [person, rider, ...]               # optional: name of learning class i + 1; default:
                                                    # labels[learning_map_inv[i + 1]]

Checks (each a `ConfigError` naming the file): integer ids in range, no duplicate key anywhere (a YAML
mapping that repeats a key is refused, never "last wins"), learning classes exactly 0..C, every class
1..C with an inverse that maps back to it, class names unique and one per class.

An adapter picks its default config by file name from its own package folder, and
`dataset.label_config` chooses another: a packaged config's name (e.g. `synlidar-19`) or a path to a
YAML file of this form. Raw ids outside the map are an error naming the label file
(`learning_labels`), never silently ignored.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import DataFileError
from superflow.schemas.errors import ConfigError
from superflow.schemas.yaml_file import load_yaml

UNDEFINED = 255  # marks raw ids the learning map does not define, so a stray id is caught, not mislabelled
LABEL_CONFIG_SUFFIX = ".yaml"


@dataclass(frozen=True)
class LabelConfig:
    """A checked learning map.

    Attributes:
        dataset: the adapter it is for.
        name: the config's name (its file stem, e.g. "semanticposs", "synlidar-19").
        source: where its facts come from.
        labels: raw id -> raw class name.
        learning_map: raw id -> learning class 0..C (0 = ignore).
        learning_map_inv: learning class 0..C -> raw id (what a prediction file holds).
        class_names: name of learning class i + 1.
        path: the file it was read from.
    """

    dataset: str
    name: str
    source: str
    labels: Mapping[int, str]
    learning_map: Mapping[int, int]
    learning_map_inv: Mapping[int, int]
    class_names: tuple[str, ...]
    path: Path

    @property
    def num_classes(self) -> int:
        """C, the learning classes besides ignore."""
        return len(self.class_names)

    def lut(self, max_raw: int) -> np.ndarray:
        """(max_raw + 1,) uint8 raw id -> learning class, `UNDEFINED` where the map says nothing."""
        return learning_lut(self.learning_map, max_raw=max_raw)


def load_label_config(path: str | Path, *, dataset: str | None = None) -> LabelConfig:
    """Read and check a label-config YAML (see the module docstring).

    Args:
        path: the file.
        dataset: when given, the adapter asking: a config for another dataset is refused.

    Raises:
        ConfigError: the file is missing, not YAML, or fails a check; the message names the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"label config {path} cannot be read ({e.strerror or e}); give an existing YAML file "
                          "or the name of one of the dataset's packaged label configs") from e
    raw = load_yaml(text, where=f"label config {path}")  # repeated keys refused
    if not isinstance(raw, dict):
        raise ConfigError(f"label config {path}: expected a mapping with labels, learning_map, learning_map_inv")
    return _checked(raw, path, dataset)


def _checked(raw: dict[str, Any], path: Path, dataset: str | None) -> LabelConfig:
    name = str(raw.get("dataset", ""))
    if not name:
        raise ConfigError(f"label config {path}: 'dataset' (the adapter it is for) is missing")
    if dataset is not None and name != dataset:
        raise ConfigError(f"label config {path} is for dataset {name!r}, not {dataset!r}")
    labels = _int_mapping(raw, "labels", path, value_type=str)
    learning = _int_mapping(raw, "learning_map", path, value_type=int)
    inverse = _int_mapping(raw, "learning_map_inv", path, value_type=int)
    unnamed = sorted(set(learning) - set(labels))
    if unnamed:
        raise ConfigError(f"label config {path}: learning_map maps raw ids {unnamed[:10]} that 'labels' does not name")
    classes = sorted(set(learning.values()))
    count = max(classes, default=0)
    if classes != list(range(count + 1)) or count >= UNDEFINED:
        raise ConfigError(f"label config {path}: learning classes must be exactly 0..C (0 = ignore, C < "
                          f"{UNDEFINED}), got {classes}")
    if sorted(inverse) != list(range(count + 1)):
        raise ConfigError(f"label config {path}: learning_map_inv must give a raw id for each class 0..{count}, "
                          f"got keys {sorted(inverse)}")
    for learned, raw_id in inverse.items():
        if learned and learning.get(raw_id) != learned:
            raise ConfigError(f"label config {path}: learning_map_inv[{learned}] = {raw_id}, which learning_map "
                              f"maps to {learning.get(raw_id)!r}, not {learned}")
    names = _class_names(raw, labels, inverse, count, path)
    return LabelConfig(dataset=name, name=path.stem, source=str(raw.get("source", "")), labels=labels,
                       learning_map=learning, learning_map_inv=inverse, class_names=names, path=path)


def _int_mapping(raw: dict[str, Any], key: str, path: Path, *, value_type: type) -> dict[int, Any]:
    value = raw.get(key)
    if not isinstance(value, dict) or not value:
        raise ConfigError(f"label config {path}: '{key}' must be a non-empty mapping")
    out: dict[int, Any] = {}
    for k, v in value.items():
        if not isinstance(k, int) or isinstance(k, bool) or k < 0:
            raise ConfigError(f"label config {path}: {key} key {k!r} is not an id >= 0")
        if not isinstance(v, value_type) or isinstance(v, bool) or (value_type is int and v < 0):
            raise ConfigError(f"label config {path}: {key}[{k}] = {v!r} is not a {value_type.__name__}"
                              + (" >= 0" if value_type is int else ""))
        out[k] = v
    return out


def _class_names(raw: dict[str, Any], labels: dict[int, str], inverse: dict[int, int], count: int,
                 path: Path) -> tuple[str, ...]:
    given = raw.get("class_names")
    if given is None:
        names = tuple(labels[inverse[i]] for i in range(1, count + 1))
    elif isinstance(given, list) and all(isinstance(n, str) and n for n in given):
        names = tuple(given)
    else:
        raise ConfigError(f"label config {path}: class_names must be a list of names")
    if len(names) != count or len(set(names)) != count:
        raise ConfigError(f"label config {path}: {count} learning classes need {count} distinct class names, "
                          f"got {list(names)}")
    return names


def packaged_configs(folder: Path) -> tuple[str, ...]:
    """The names of the label configs packaged in an adapter's folder (file stems, sorted)."""
    return tuple(sorted(p.stem for p in folder.glob("*" + LABEL_CONFIG_SUFFIX)))


def resolve_label_config(choice: str, *, folder: Path, default: str, dataset: str) -> LabelConfig:
    """The label config `dataset.label_config` names for one adapter.

    Args:
        choice: "" (the default), the name of a config packaged in `folder`, or a path to a YAML file.
        folder: the adapter's package folder, holding `<name>.yaml` files.
        default: the default config's name.
        dataset: the adapter's name (a config for another dataset is refused).

    Raises:
        ConfigError: an unknown name (listing the packaged ones) or a bad file.
    """
    name = choice or default
    packaged = folder / f"{name}{LABEL_CONFIG_SUFFIX}"
    if packaged.is_file():
        return load_label_config(packaged, dataset=dataset)
    if choice and (choice.endswith((".yaml", ".yml")) or "/" in choice):
        return load_label_config(choice, dataset=dataset)
    raise ConfigError(f"dataset.label_config={choice!r}: not a label config of {dataset} "
                      f"(packaged: {', '.join(packaged_configs(folder))}) nor a .yaml file")


def learning_lut(learning_map: Mapping[int, int], *, max_raw: int) -> np.ndarray:
    """A lookup table raw id -> learning class.

    Args:
        learning_map: raw id (0..max_raw) -> learning class (0..254, 0 = ignore).
        max_raw: the largest raw id the files can hold (SemanticKITTI's 16-bit semantic field: 0xFFFF).

    Returns:
        (max_raw + 1,) uint8; ids the map does not define hold `UNDEFINED`.

    Raises:
        ConfigError: a key or value is not an int in range.
    """
    lut = np.full(max_raw + 1, UNDEFINED, dtype=np.uint8)
    for raw, learned in learning_map.items():
        ok_raw = isinstance(raw, int) and not isinstance(raw, bool) and 0 <= raw <= max_raw
        ok_learned = isinstance(learned, int) and not isinstance(learned, bool) and 0 <= learned < UNDEFINED
        if not (ok_raw and ok_learned):
            raise ConfigError(
                f"learning_map entry {raw!r}: {learned!r} must map a raw id 0..{max_raw} to a class 0..{UNDEFINED - 1}"
            )
        lut[raw] = learned
    return lut


def learning_labels(raw: np.ndarray, lut: np.ndarray, *, where: Path | str) -> np.ndarray:
    """Map raw label ids to learning classes.

    Args:
        raw: (N,) integer raw ids (the semantic part only: a caller strips instance bits first).
        lut: a table from `learning_lut`.
        where: the file the labels came from, for the error message.

    Returns:
        (N,) uint8 learning classes, 0 = ignore.

    Raises:
        DataFileError: an id is not in the learning map (or beyond the table).
    """
    ids = np.asarray(raw).astype(np.int64, copy=False)
    outside = (ids < 0) | (ids >= lut.shape[0])
    out = np.full(ids.shape, UNDEFINED, dtype=np.uint8)
    out[~outside] = lut[ids[~outside]]
    bad = out == UNDEFINED
    if np.any(bad):
        unknown = np.unique(ids[bad]).tolist()
        raise DataFileError(
            f"label file {where} holds ids {unknown[:10]} that the learning map does not define "
            f"({int(bad.sum())} points); the file is corrupt or needs another dataset.label_config"
        )
    return out
