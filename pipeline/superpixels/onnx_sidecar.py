"""The sidecar JSON beside an exported superpixel model: what each output channel means.

`superflow-pipeline export-vfm --out FILE.onnx` writes ``FILE.onnx.json`` (the model's full file name
plus ``.json``). The ONNX backend reads it when it exists, so a run needs only the model path:

    format            "superflow.vfm-sidecar"
    contract_version  1 (`CONTRACT_VERSION`; another version is refused)
    arch              "segformer" | "clipseg"
    output            "logits" (the score output's name in the ONNX graph)
    vocabulary        one name per output channel (a class name, or a CLIPSeg prompt)
    classes           per vocabulary entry, the nuScenes-16 class it stands for, or "ignore"
    input_size        [H, W] the model was exported at
    mean, std         RGB normalisation of pixel / 255 the model expects
    source            {"model_id", "weights" ("pretrained" | "random-init"), "weights_sha256",
                       "seed" (random-init only), "tokenizer" (clipseg only)}
    onnx_sha256       SHA-256 of the ONNX file it describes (a stale sidecar is refused)
    max_abs_diff      torch vs onnxruntime on random input at export time

Folding: the backend takes each pixel's arg-max vocabulary entry and maps it through `classes` to the
17-id space of the `synthetic_gt` backend: 0 = ignore (sky and unmapped), 1..16 = the nuScenes-16
classes in `superflow.schemas.constants.CLASS_NAMES` order. Several prompts (or Cityscapes classes)
of one class therefore become one class id.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import ModelContractError
from superflow.schemas.constants import CLASS_NAMES, IGNORE_LABEL, NUM_CLASSES

logger = logging.getLogger(__name__)

SIDECAR_FORMAT = "superflow.vfm-sidecar"
CONTRACT_VERSION = 1
IGNORE = "ignore"
RANDOM_INIT = "random-init"
PRETRAINED = "pretrained"
# The sidecar's class id space: 0 = ignore plus the 16 classes, as `synthetic_gt`.
SIDECAR_NUM_CLASSES = NUM_CLASSES + 1
MIN_STD = 1.0 / 255.0  # one grey level of pixel / 255


@dataclass(frozen=True)
class Sidecar:
    """The parsed sidecar (field meanings in the module docstring)."""

    arch: str
    vocabulary: tuple[str, ...]
    classes: tuple[str, ...]
    input_size: tuple[int, int]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    source: dict[str, Any] = field(default_factory=dict)
    onnx_sha256: str = ""
    max_abs_diff: float | None = None
    output: str = "logits"
    contract_version: int = CONTRACT_VERSION
    format: str = SIDECAR_FORMAT

    @property
    def random_init(self) -> bool:
        return self.source.get("weights") == RANDOM_INIT

    def class_lut(self) -> np.ndarray:
        """(K,) int16: vocabulary index -> class id in 0..16 (0 = ignore)."""
        return np.array([class_id_or_ignore(name) for name in self.classes], dtype=np.int16)

    def to_json(self) -> str:
        data = asdict(self)
        data["vocabulary"], data["classes"] = list(self.vocabulary), list(self.classes)
        data["input_size"], data["mean"], data["std"] = list(self.input_size), list(self.mean), list(self.std)
        return json.dumps(data, indent=2, sort_keys=True) + "\n"


def class_id_or_ignore(name: str) -> int:
    """0 for "ignore", else the stored nuScenes-16 label id (1..16)."""
    if name == IGNORE:
        return IGNORE_LABEL
    if name not in CLASS_NAMES:
        raise ModelContractError(f"unknown class {name!r}; use one of {list(CLASS_NAMES)} or {IGNORE!r}")
    return CLASS_NAMES.index(name) + 1


def sidecar_path(model_path: str | Path) -> Path:
    """``FILE.onnx`` -> ``FILE.onnx.json``."""
    path = Path(model_path)
    return path.with_name(path.name + ".json")


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _pair(value: Any, kind: type, n: int, key: str, path: Path) -> tuple:
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise ModelContractError(f"sidecar {path}: {key!r} must be a list of {n} finite numbers, got {value!r:.80}; "
                                 "re-export the model with superflow-pipeline export-vfm")
    return tuple(kind(v) for v in value)


def check_normalisation(mean: Any, std: Any, where: str) -> None:
    """ModelContractError unless `mean` and `std` can normalise pixel / 255 (values in [0, 1]): each mean
    in [0, 1], each std in [1/255, 1] (a std under one grey level would blow the input up, a zero one
    divide by zero), all finite."""
    fix = "re-export the model with superflow-pipeline export-vfm (or set superpixels.onnx.mean / std)"
    values = [*mean, *std]
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ModelContractError(f"{where}: mean {list(mean)} and std {list(std)} must be finite numbers; {fix}")
    if not all(0.0 <= m <= 1.0 for m in mean):
        raise ModelContractError(f"{where}: mean {list(mean)} must lie in [0, 1], the range of pixel / 255; {fix}")
    if not all(MIN_STD <= s <= 1.0 for s in std):
        raise ModelContractError(f"{where}: std {list(std)} must lie in [1/255, 1] (one grey level to the whole "
                                 f"range of pixel / 255); {fix}")


def parse_sidecar(data: Any, path: Path) -> Sidecar:
    """Validate a loaded sidecar dict; every error names `path` and says to re-export."""
    fix = "re-export the model with superflow-pipeline export-vfm"
    if not isinstance(data, dict) or data.get("format") != SIDECAR_FORMAT:
        raise ModelContractError(f"{path} is not a {SIDECAR_FORMAT} file; {fix}")
    if data.get("contract_version") != CONTRACT_VERSION:
        raise ModelContractError(f"sidecar {path} has contract_version {data.get('contract_version')!r}, "
                                 f"this version reads {CONTRACT_VERSION}; {fix}")
    vocabulary, classes = data.get("vocabulary"), data.get("classes")
    if (not isinstance(vocabulary, list) or not isinstance(classes, list) or not vocabulary
            or len(vocabulary) != len(classes) or not all(isinstance(v, str) for v in vocabulary + classes)):
        raise ModelContractError(f"sidecar {path}: 'vocabulary' and 'classes' must be non-empty lists of names "
                                 f"of equal length; {fix}")
    for name in classes:
        class_id_or_ignore(name)
    source, max_abs_diff = data.get("source") or {}, data.get("max_abs_diff")
    if not isinstance(source, dict):
        raise ModelContractError(f"sidecar {path}: 'source' must be a mapping (model_id, weights, ...), got "
                                 f"{source!r:.80}; {fix}")
    if max_abs_diff is not None and not (isinstance(max_abs_diff, (int, float)) and not isinstance(max_abs_diff, bool)):
        raise ModelContractError(f"sidecar {path}: 'max_abs_diff' must be a number, got {max_abs_diff!r:.80}; {fix}")
    for key in ("arch", "output", "onnx_sha256"):
        if key in data and not isinstance(data[key], str):
            raise ModelContractError(f"sidecar {path}: {key!r} must be a string, got {data[key]!r:.80}; {fix}")
    if "arch" not in data:
        raise ModelContractError(f"sidecar {path} lacks the key 'arch'; {fix}")
    input_size = _pair(data.get("input_size"), int, 2, "input_size", path)
    if min(input_size) < 1 or any(float(v) != int(v) for v in data["input_size"]):
        raise ModelContractError(f"sidecar {path}: 'input_size' must be two positive whole numbers, got "
                                 f"{data['input_size']}; {fix}")
    mean, std = _pair(data.get("mean"), float, 3, "mean", path), _pair(data.get("std"), float, 3, "std", path)
    check_normalisation(mean, std, f"sidecar {path}")
    return Sidecar(arch=data["arch"], vocabulary=tuple(vocabulary), classes=tuple(classes), input_size=input_size,
                   mean=mean, std=std, source=dict(source), onnx_sha256=data.get("onnx_sha256", ""),
                   max_abs_diff=max_abs_diff, output=data.get("output", "logits"))


def read_sidecar(path: str | Path, model_path: str | Path | None = None) -> Sidecar:
    """Read and validate a sidecar; with `model_path`, also check that it describes that file.

    Raises:
        ModelContractError: unreadable or malformed sidecar, or one written for another model file.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as error:
        raise ModelContractError(f"cannot read sidecar {path}: {error}; re-export the model or delete it") from error
    sidecar = parse_sidecar(data, path)
    if model_path is not None and sidecar.onnx_sha256 and file_sha256(Path(model_path)) != sidecar.onnx_sha256:
        raise ModelContractError(f"sidecar {path} describes another file than {model_path} (SHA-256 differs); "
                                 "re-export both with superflow-pipeline export-vfm")
    return sidecar
