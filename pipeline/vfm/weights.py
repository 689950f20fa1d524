"""Where a model's weights come from: a local Hugging Face folder, a hub id, or random init.

A folder is what `save_pretrained` writes (``config.json`` plus ``model.safetensors`` or
``pytorch_model.bin``; CLIPSeg also needs its tokenizer files). Anything that is not an existing path
and does not look like one (``/``, ``.``, ``~`` first) is taken as a hub id: the local Hugging Face
cache is tried first, then the hub, after a quick reachability check so that a machine without
network gets one clear error instead of minutes of retries.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import torch

from superflow.pipeline.base.errors import ExportError
from superflow.pipeline.superpixels.onnx_sidecar import PRETRAINED, RANDOM_INIT

logger = logging.getLogger(__name__)

_WEIGHT_FILES = ("model.safetensors", "pytorch_model.bin", "model.safetensors.index.json",
                 "pytorch_model.bin.index.json")
_PROXY_VARIABLES = ("HTTPS_PROXY", "https_proxy", "HTTP_PROXY", "http_proxy", "ALL_PROXY", "all_proxy")


@dataclass(frozen=True)
class WeightSource:
    """Resolved `--weights` / `--random-init`.

    Attributes:
        kind: "folder", "hub" or "random-init".
        location: the folder path or hub id ("" for random init).
        seed: the random-init seed (None otherwise).
    """

    kind: str
    location: str = ""
    seed: int | None = None

    @property
    def label(self) -> str:
        """What the sidecar's ``source.weights`` says."""
        return RANDOM_INIT if self.kind == RANDOM_INIT else PRETRAINED


def resolve_source(weights: str | None, random_init: bool, seed: int) -> WeightSource:
    """Classify the weight argument; exactly one of `weights` and `random_init` must be given.

    Raises:
        ExportError: neither or both given, or a path-like argument that does not exist.
    """
    if (weights is None) == (not random_init):
        raise ExportError("give exactly one of --weights DIR_OR_HUB_ID and --random-init")
    if random_init:
        return WeightSource(RANDOM_INIT, "", seed)
    path = Path(weights).expanduser()
    if path.is_dir():
        return WeightSource("folder", str(path))
    if path.exists() or weights.startswith(("/", ".", "~")) or weights.endswith(os.sep) or weights.count("/") > 1:
        raise ExportError(f"weights folder {weights} does not exist (or is not a folder); pass a folder that "
                          "save_pretrained wrote (config.json + weights) or a hub id such as org/name")
    return WeightSource("hub", weights)


def check_folder(source: WeightSource, model_type: str) -> dict[str, Any]:
    """The folder's config.json, checked to hold weights of `model_type`.

    Raises:
        ExportError: no config.json, unreadable, another architecture, or no weight file.
    """
    folder = Path(source.location)
    config_file = folder / "config.json"
    if not config_file.is_file():
        raise ExportError(f"weights folder {folder} has no config.json; pass the folder that save_pretrained wrote")
    try:
        config = json.loads(config_file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ExportError(f"cannot read {config_file}: {error}") from error
    found = config.get("model_type") if isinstance(config, dict) else None
    if found != model_type:
        raise ExportError(f"weights folder {folder} holds a {found!r} model (config.json model_type), not "
                          f"{model_type!r}; pass --arch {found} if it is supported, or a {model_type} folder")
    if not any((folder / name).is_file() for name in _WEIGHT_FILES):
        raise ExportError(f"weights folder {folder} has config.json but no weights ({' or '.join(_WEIGHT_FILES[:2])}); "
                          "save the model with save_pretrained")
    return config


def check_hub_reachable(hub_id: str) -> None:
    """Fail fast, naming the id and the fix, when the Hugging Face hub cannot be reached."""
    if any(os.environ.get(name) for name in _PROXY_VARIABLES):
        return  # A proxy decides reachability; let the download say what went wrong.
    if os.environ.get("HF_HUB_OFFLINE", "").lower() in ("1", "true", "yes"):
        reason = "HF_HUB_OFFLINE is set"
    else:
        endpoint = urlparse(os.environ.get("HF_ENDPOINT", "https://huggingface.co"))
        port = endpoint.port or (443 if endpoint.scheme == "https" else 80)
        try:
            socket.create_connection((endpoint.hostname or "", port), timeout=5).close()
            return
        except OSError as error:
            reason = f"{endpoint.hostname}:{port} is unreachable ({error})"
    raise ExportError(
        f"hub id {hub_id!r} is not in the local Hugging Face cache and {reason}; on a machine with internet run "
        f"`AutoModel.from_pretrained('{hub_id}').save_pretrained(DIR)` (and the processor's, for clipseg), copy DIR "
        "here and pass --weights DIR"
    )


def load_pretrained(cls: Any, source: WeightSource, model_type: str) -> Any:
    """`cls.from_pretrained` for a folder or hub id, with our errors.

    Raises:
        ExportError: see `check_folder` and `check_hub_reachable`; or the weights do not load.
    """
    if source.kind == "folder":
        check_folder(source, model_type)
        return _from_pretrained(cls, source.location, model_type, local_files_only=True)
    try:
        return _from_pretrained(cls, source.location, model_type, local_files_only=True)
    except ExportError:
        check_hub_reachable(source.location)
        return _from_pretrained(cls, source.location, model_type, local_files_only=False)


def _from_pretrained(cls: Any, location: str, model_type: str, *, local_files_only: bool) -> Any:
    try:
        model = cls.from_pretrained(location, local_files_only=local_files_only)
    except (OSError, ValueError, RuntimeError) as error:
        raise ExportError(f"cannot load {model_type} weights from {location}: {error}") from error
    if getattr(model.config, "model_type", None) != model_type:
        raise ExportError(f"{location} holds a {model.config.model_type!r} model, not {model_type!r}; "
                          f"pass --arch {model.config.model_type} if supported")
    return model.eval()


def state_dict_sha256(model: torch.nn.Module) -> str:
    """SHA-256 over the model's state dict: every tensor's name, dtype, shape and bytes, in key order.

    Independent of the file format (safetensors or .bin) and of where the weights came from.
    """
    digest = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def preprocessor_norm(source: WeightSource) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """(image_mean, image_std) from a folder's preprocessor_config.json, when it has one."""
    if source.kind != "folder":
        return None
    path = Path(source.location) / "preprocessor_config.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        mean, std = tuple(float(v) for v in data["image_mean"]), tuple(float(v) for v in data["image_std"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ExportError(f"cannot read image_mean/image_std from {path}: {error}") from error
    if len(mean) != 3 or len(std) != 3:
        raise ExportError(f"{path}: image_mean and image_std need 3 values each")
    return mean, std
