"""Checks that an ONNX model and a text-embedding file follow the contract of `onnx_backend`.

Everything static is checked at load time (names, element types, ranks, fixed sizes); dimensions the
model leaves dynamic are checked after the first run by the backend.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort

from superflow.pipeline.base.errors import ModelContractError

logger = logging.getLogger(__name__)

INPUT_NAME = "image"
SCORE_OUTPUTS = ("logits", "embeddings")
INSTANCE_OUTPUT = "instances"
_FLOAT_TYPES = ("tensor(float)", "tensor(float16)", "tensor(double)")
_INT_TYPES = tuple(f"tensor({t})" for t in ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32"))
_MAX_CLASSES = int(np.iinfo(np.int16).max)


@dataclass(frozen=True)
class ModelContract:
    """What the loaded model turned out to be.

    Attributes:
        input_name: always "image".
        batch: fixed batch size, or None when dynamic.
        input_size: fixed (H, W) input size, or None when dynamic.
        kind: "logits" or "embeddings".
        channels: K (logits) or D (embeddings) when fixed in the model, else None.
        output_names: outputs to fetch, score output first, then "instances" when present.
    """

    input_name: str
    batch: int | None
    input_size: tuple[int, int] | None
    kind: str
    channels: int | None
    output_names: tuple[str, ...]

    @property
    def has_instances(self) -> bool:
        return INSTANCE_OUTPUT in self.output_names


def _fixed(dim: object) -> int | None:
    """A static dimension as int, None for a symbolic or unknown one."""
    return dim if isinstance(dim, int) and dim > 0 else None


def _describe(arg: ort.NodeArg) -> str:
    return f"{arg.name!r} {arg.type} {list(arg.shape)}"


def _check_input(inputs: list[ort.NodeArg], path: Path) -> tuple[int | None, tuple[int, int] | None]:
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        raise ModelContractError(
            f"{path}: expected exactly one input named {INPUT_NAME!r}, found {[_describe(a) for a in inputs]}; "
            f"export with input_names=[{INPUT_NAME!r}]"
        )
    arg = inputs[0]
    shape = list(arg.shape)
    if arg.type != "tensor(float)" or len(shape) != 4 or _fixed(shape[1]) != 3:
        raise ModelContractError(f"{path}: input {_describe(arg)} must be float32 (B, 3, H, W)")
    height, width = _fixed(shape[2]), _fixed(shape[3])
    if (height is None) != (width is None):
        raise ModelContractError(f"{path}: input {_describe(arg)} must fix both H and W or neither")
    return _fixed(shape[0]), None if height is None or width is None else (height, width)


def _check_outputs(outputs: list[ort.NodeArg], path: Path) -> tuple[str, int | None, tuple[str, ...]]:
    by_name = {arg.name: arg for arg in outputs}
    unknown = sorted(set(by_name) - set(SCORE_OUTPUTS) - {INSTANCE_OUTPUT})
    scores = [name for name in SCORE_OUTPUTS if name in by_name]
    if unknown or len(scores) != 1:
        raise ModelContractError(
            f"{path}: outputs {[_describe(a) for a in outputs]} must be exactly one of {list(SCORE_OUTPUTS)} "
            f"plus optionally {INSTANCE_OUTPUT!r}, nothing else"
        )
    kind = scores[0]
    arg = by_name[kind]
    if arg.type not in _FLOAT_TYPES or len(arg.shape) != 4:
        raise ModelContractError(f"{path}: output {_describe(arg)} must be a float (B, C, h, w) tensor")
    channels = _fixed(arg.shape[1])
    if kind == "logits" and channels is not None and channels > _MAX_CLASSES:
        raise ModelContractError(f"{path}: {channels} classes do not fit an int16 class map (max {_MAX_CLASSES})")
    names = (kind,)
    if INSTANCE_OUTPUT in by_name:
        inst = by_name[INSTANCE_OUTPUT]
        if inst.type not in _INT_TYPES or len(inst.shape) != 3:
            raise ModelContractError(f"{path}: output {_describe(inst)} must be an integer (B, h, w) tensor")
        names += (INSTANCE_OUTPUT,)
    return kind, channels, names


def inspect_model(session: ort.InferenceSession, path: Path, text: np.ndarray | None) -> ModelContract:
    """Check a loaded model (and its text embeddings, if any) against the contract.

    Args:
        session: the onnxruntime session of `path`.
        path: the model file, named in every error.
        text: (K, D) float32 text embeddings, or None.

    Returns:
        The contract the model follows.

    Raises:
        ModelContractError: the model's inputs or outputs, or the text embeddings, do not fit.
    """
    batch, input_size = _check_input(session.get_inputs(), path)
    kind, channels, names = _check_outputs(session.get_outputs(), path)
    if kind == "embeddings" and text is None:
        raise ModelContractError(
            f"{path} outputs embeddings; set text_embeddings to a (K, D) .npy of prompt embeddings"
        )
    if kind == "logits" and text is not None:
        raise ModelContractError(f"{path} outputs class logits; text_embeddings apply only to an embeddings model")
    if kind == "embeddings" and text is not None and channels is not None and channels != text.shape[1]:
        raise ModelContractError(
            f"{path} outputs D={channels} embeddings but the text embeddings have D={text.shape[1]}"
        )
    return ModelContract(INPUT_NAME, batch, input_size, kind, channels, names)


def load_text_embeddings(path: str | Path) -> np.ndarray:
    """Read a (K, D) float array of text-prompt embeddings, one row per class.

    Raises:
        ModelContractError: missing or unreadable file, wrong rank or dtype, non-finite or zero rows,
            or more classes than an int16 class map holds.
    """
    path = Path(path)
    try:
        text = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise ModelContractError(f"cannot read text embeddings {path}: {error}") from error
    if text.ndim != 2 or not np.issubdtype(text.dtype, np.floating) or min(text.shape) < 1:
        raise ModelContractError(f"text embeddings {path} must be a float (K, D) array, got {text.dtype} {text.shape}")
    if text.shape[0] > _MAX_CLASSES:
        raise ModelContractError(f"text embeddings {path}: {text.shape[0]} classes exceed the int16 class map")
    if not np.isfinite(text).all() or not np.linalg.norm(text, axis=1).all():
        raise ModelContractError(f"text embeddings {path} hold non-finite values or all-zero rows")
    return text.astype(np.float32)
