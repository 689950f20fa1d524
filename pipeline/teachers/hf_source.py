"""Where a Hugging Face teacher's files are: a model folder, or a hub id found in the local HF cache.

A folder is what `save_pretrained` writes: `config.json` plus `model.safetensors` (or a sharded
`model.safetensors.index.json` and the shards it names). A hub id (`facebook/dinov2-base`) is looked up
in the local Hugging Face cache only (`HF_HUB_CACHE`, `HF_HOME`), as with `HF_HUB_OFFLINE=1`: the
pipeline never downloads. Weights are read from safetensors only: a `pytorch_model.bin` is a pickle,
which can run code when loaded, so a folder holding only that is refused with the command that converts it.

Nothing here imports torch or transformers (the fingerprint and the run's preflight call it on the
driver); `huggingface_hub` is imported only to resolve a hub id.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import CheckpointError

logger = logging.getLogger(__name__)

HF_TEACHER_NAME = "hf"  # features.teacher.name of this backend
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
WEIGHTS_INDEX_FILE = "model.safetensors.index.json"
PICKLE_FILES = ("pytorch_model.bin", "pytorch_model.bin.index.json")
PREPROCESSOR_FILE = "preprocessor_config.json"
INSTALL_HINT = "install the vfm extra (pip install -e '.[vfm]'), which brings transformers and safetensors"


@dataclass(frozen=True)
class HfFolder:
    """A resolved Hugging Face model folder.

    Attributes:
        location: what the config said (`features.teacher.checkpoint`): a folder path or a hub id.
        label: the hub id, or the folder's name: what the teacher's name shows after "hf:".
        folder: the folder holding the files (for a hub id, its snapshot in the local cache).
    """

    location: str
    label: str
    folder: Path

    @property
    def config_file(self) -> Path:
        return self.folder / CONFIG_FILE


def looks_like_path(location: str) -> bool:
    """True when `location` can only be a path (a hub id is `name` or `org/name`)."""
    return location.startswith(("/", ".", "~")) or location.endswith(os.sep) or location.count("/") > 1


def resolve_hf_folder(location: str) -> HfFolder:
    """The folder of `location`: an existing folder, or the cached snapshot of a hub id.

    Raises:
        CheckpointError: a path that is not a folder, or a hub id absent from the local cache.
    """
    if not location:
        raise CheckpointError("no Hugging Face model given: pass a folder that save_pretrained wrote or a hub id")
    path = Path(location).expanduser()
    if path.is_dir():
        return HfFolder(location=location, label=path.resolve().name, folder=path)
    if path.exists() or looks_like_path(location):
        raise CheckpointError(
            f"Hugging Face teacher folder {location} does not exist (or is not a folder); pass the folder that "
            f"save_pretrained wrote ({CONFIG_FILE} + {WEIGHTS_FILE}) or a hub id such as facebook/dinov2-base"
        )
    return HfFolder(location=location, label=location, folder=_cached_snapshot(location))


def _cached_snapshot(hub_id: str) -> Path:
    try:
        from huggingface_hub import try_to_load_from_cache
    except ImportError as error:
        raise CheckpointError(f"resolving hub id {hub_id!r} needs huggingface_hub: {INSTALL_HINT}") from error
    try:
        found = try_to_load_from_cache(hub_id, CONFIG_FILE)
    except ValueError as error:  # an id huggingface_hub refuses (bad characters, too many parts)
        raise CheckpointError(f"{hub_id!r} is neither a folder nor a valid hub id: {error}") from error
    if not isinstance(found, str):  # None, or the cache's "known not to exist" marker
        raise CheckpointError(
            f"hub id {hub_id!r} is not in the local Hugging Face cache and nothing is downloaded here; on a "
            f"machine with internet run `hf download {hub_id} {CONFIG_FILE} {WEIGHTS_FILE} --local-dir DIR` "
            "(huggingface_hub's CLI), copy DIR here and pass features.teacher.checkpoint=DIR, or copy that "
            "machine's Hugging Face cache (HF_HUB_CACHE) here"
        )
    logger.info("hub id %s: using the cached snapshot %s", hub_id, Path(found).parent)
    return Path(found).parent


def weight_files(source: HfFolder) -> tuple[Path, ...]:
    """The safetensors files of the folder: `model.safetensors`, or the index and every shard it names.

    Raises:
        CheckpointError: no safetensors weights (a pickle-only folder says how to convert it), or an
            unreadable index.
    """
    folder = source.folder
    if (folder / WEIGHTS_FILE).is_file():
        return (folder / WEIGHTS_FILE,)
    index = folder / WEIGHTS_INDEX_FILE
    if index.is_file():
        return (index, *_shards(index))
    if any((folder / name).is_file() for name in PICKLE_FILES):
        raise CheckpointError(
            f"{folder} holds only pickled weights ({PICKLE_FILES[0]}), which can run code when loaded; the "
            f"teacher reads {WEIGHTS_FILE} only. Convert it once where you trust the file: "
            f"`AutoModel.from_pretrained(DIR).save_pretrained(DIR)` writes {WEIGHTS_FILE}"
        )
    raise CheckpointError(
        f"{source.location}: {folder} has no {WEIGHTS_FILE} (nor {WEIGHTS_INDEX_FILE}); pass the folder that "
        "save_pretrained wrote, or download the weights file of the hub id into the cache"
    )


def _shards(index: Path) -> tuple[Path, ...]:
    data = read_json(index)
    weight_map = data.get("weight_map") if isinstance(data, dict) else None
    if not isinstance(weight_map, dict) or not weight_map:
        raise CheckpointError(f"{index} has no weight_map; rewrite the folder with save_pretrained")
    names = sorted(set(weight_map.values()))
    if any(not isinstance(name, str) or Path(name).name != name for name in names):
        raise CheckpointError(f"{index}: the weight_map must name shard files of its own folder, got {names[:3]}")
    return tuple(index.parent / name for name in names)


def read_json(path: Path) -> Any:
    """The JSON content of `path`; CheckpointError naming the file when it is absent or malformed."""
    if not path.is_file():
        raise CheckpointError(f"{path} does not exist; a Hugging Face model folder needs it "
                              "(save_pretrained writes it)")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise CheckpointError(f"cannot read {path}: {error}") from error


def read_hf_config(source: HfFolder) -> dict[str, Any]:
    """The folder's config.json as a dict (it must name its `model_type`)."""
    data = read_json(source.config_file)
    if not isinstance(data, dict) or not isinstance(data.get("model_type"), str):
        raise CheckpointError(f"{source.config_file} has no model_type; pass a folder that save_pretrained wrote")
    return data


def check_normalisation(source: HfFolder, mean: tuple[float, ...], std: tuple[float, ...]) -> None:
    """Refuse a folder whose preprocessor_config.json normalises otherwise than the teachers do.

    Every teacher is fed images normalised with `mean` and `std` (ImageNet); the processor file, when
    the folder has one (hub downloads do, save_pretrained of a model alone does not), must agree.
    """
    path = source.folder / PREPROCESSOR_FILE
    if not path.is_file():
        return
    data = read_json(path)
    try:
        found_mean = tuple(float(v) for v in data["image_mean"])
        found_std = tuple(float(v) for v in data["image_std"])
    except (KeyError, TypeError, ValueError):
        return  # a processor without per-channel statistics says nothing about them
    if not (_close(found_mean, mean) and _close(found_std, std)):
        raise CheckpointError(
            f"{path}: the model was trained on images normalised with mean {found_mean} and std {found_std}, "
            f"but teachers are fed images normalised with the ImageNet mean {mean} and std {std}; this "
            "model needs another normalisation, which the pipeline does not offer"
        )


def _close(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return len(a) == len(b) and all(abs(x - y) <= 1e-3 for x, y in zip(a, b))


def hf_teacher_files(location: str) -> tuple[str, ...]:
    """The files a Hugging Face teacher reads (config.json, then the weights), for its fingerprint.

    When the folder or its weights cannot be resolved the location itself is returned, which stats as
    absent; the run's preflight refuses such a config before any work.
    """
    try:
        source = resolve_hf_folder(location)
        return (str(source.config_file), *(str(path) for path in weight_files(source)))
    except CheckpointError:
        return (location,)
