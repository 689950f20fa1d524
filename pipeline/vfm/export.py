"""Export a segmentation model to the superpixel ONNX contract, check it, write it and its sidecar.

`export_vfm` builds the model (`segformer` or `clipseg`), exports it with torch's dynamo exporter at a
fixed input size and a dynamic batch, loads the result in onnxruntime, checks it against the contract
inspector (`superpixels.onnx_contract`) and against torch on random input, and only then moves
``FILE.onnx`` and ``FILE.onnx.json`` into place (each written under a temporary name and renamed, so
a failure leaves no half-written file; a crash between the two renames leaves a sidecar whose
``onnx_sha256`` no longer matches, which the backend refuses).
"""

from __future__ import annotations

import contextlib
import io
import logging
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from superflow.pipeline.base.errors import ExportError, ModelContractError
from superflow.pipeline.superpixels.onnx_contract import INPUT_NAME, inspect_model
from superflow.pipeline.superpixels.onnx_sidecar import CONTRACT_VERSION, Sidecar, file_sha256, sidecar_path
from superflow.pipeline.vfm import clipseg, segformer
from superflow.pipeline.vfm.segformer import BuiltModel
from superflow.pipeline.vfm.weights import WeightSource, preprocessor_norm, resolve_source, state_dict_sha256
from superflow.schemas.atomic import atomic_path

logger = logging.getLogger(__name__)

ARCHS = ("segformer", "clipseg")
OUTPUT_NAME = "logits"
_CHECK_BATCH = 2  # > 1, so that the exported batch dimension stays dynamic
_RELATIVE_TOLERANCE = 1e-3


@dataclass(frozen=True)
class ExportRequest:
    """What `superflow-pipeline export-vfm` was asked.

    Attributes:
        arch: one of `ARCHS`.
        out: the ``.onnx`` file to write (its sidecar goes to ``out + ".json"``).
        weights: a Hugging Face folder or hub id; None with `random_init`.
        random_init: export random weights (labelled so in the sidecar).
        seed: torch seed of the random init.
        tiny: random init on a tiny configuration (tests); needs `random_init`.
        input_size: (H, W) to export at; None takes the architecture's default.
    """

    arch: str
    out: Path
    weights: str | None = None
    random_init: bool = False
    seed: int = 0
    tiny: bool = False
    input_size: tuple[int, int] | None = None


@dataclass(frozen=True)
class ExportResult:
    """Where the files went, what the sidecar says, and how long it took."""

    model_path: Path
    sidecar_path: Path
    sidecar: Sidecar
    seconds: float


def _build(request: ExportRequest, source: WeightSource, size: tuple[int, int]) -> BuiltModel:
    if request.arch == "segformer":
        return segformer.build_segformer(source, tiny=request.tiny)
    if request.arch == "clipseg":
        return clipseg.build_clipseg(source, tiny=request.tiny, input_size=size)
    raise ExportError(f"unknown --arch {request.arch!r}; known: {list(ARCHS)}")


def _defaults(arch: str) -> tuple[tuple[int, int], tuple[float, ...], tuple[float, ...]]:
    module = segformer if arch == "segformer" else clipseg
    return module.DEFAULT_INPUT_SIZE, module.MEAN, module.STD


# Third-party messages the export prints that say nothing about the user's model, each matched narrowly
# (category and message, or logger and message), so that any other warning still shows:
# torch's pytree, pickled by the dynamo exporter, warns about its own deprecated LeafSpec check;
# the exporter's op registry notes that torchvision's ops (nms, roi_align, ...) cannot be registered
# without torchvision, which neither SegFormer nor CLIPSeg uses.
HARMLESS_WARNINGS: tuple[tuple[type[Warning], str], ...] = (
    (FutureWarning, r"`isinstance\(treespec, LeafSpec\)` is deprecated"),
)
HARMLESS_LOGS: tuple[tuple[str, str], ...] = (
    ("torch.onnx._internal.exporter._registration", "torchvision is not installed. Skipping torchvision::"),
)


class _DropPrefix(logging.Filter):
    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = prefix

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(self.prefix)


@contextlib.contextmanager
def quiet_exporter() -> Iterator[None]:
    """Silence HARMLESS_WARNINGS and HARMLESS_LOGS (and nothing else) while exporting."""
    filters = [(logging.getLogger(name), _DropPrefix(prefix)) for name, prefix in HARMLESS_LOGS]
    for log, flt in filters:
        log.addFilter(flt)
    try:
        with warnings.catch_warnings():
            for category, message in HARMLESS_WARNINGS:
                warnings.filterwarnings("ignore", message=message, category=category)
            yield
    finally:
        for log, flt in filters:
            log.removeFilter(flt)


def export_onnx(module: torch.nn.Module, size: tuple[int, int], path: Path) -> None:
    """torch.onnx.export (dynamo) of image -> logits at (H, W) = `size`, batch dynamic, weights inline."""
    example = torch.zeros((_CHECK_BATCH, 3, *size), dtype=torch.float32)
    batch = torch.export.Dim("batch", min=1, max=1024)
    chatter = io.StringIO()  # the exporter prints its progress; keep it for the debug log instead
    try:
        with contextlib.redirect_stdout(chatter), quiet_exporter():
            program = torch.onnx.export(module, (example,), None, input_names=[INPUT_NAME],
                                        output_names=[OUTPUT_NAME], dynamic_shapes={"image": {0: batch}},
                                        dynamo=True, verbose=False)
            program.save(str(path), external_data=False)
    except Exception as error:  # the exporter raises many types; all mean the same to the user
        raise ExportError(f"torch.onnx.export failed for {path.name}: {type(error).__name__}: {error}") from error
    finally:
        logger.debug("torch.onnx.export: %s", chatter.getvalue())


def check_exported(path: Path, module: torch.nn.Module, size: tuple[int, int], channels: int, *,
                   name: Path, seed: int = 0) -> float:
    """Contract check and torch-vs-onnxruntime check of an exported file; the max abs difference.

    Raises:
        ModelContractError: the file breaks the contract (named `name`).
        ExportError: outputs disagree beyond 1e-3 of their scale.
    """
    try:
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime's pybind errors share no base class worth naming
        raise ModelContractError(f"onnxruntime cannot load the exported {name}: {error}") from error
    contract = inspect_model(session, name, None)
    if contract.input_size != size or contract.channels != channels or contract.kind != OUTPUT_NAME:
        raise ModelContractError(f"{name}: exported as {contract}, expected a {size} input and {channels} logits "
                                 "channels (one per vocabulary entry)")
    image = torch.from_numpy(np.random.default_rng(seed).standard_normal((_CHECK_BATCH, 3, *size), dtype=np.float32))
    with torch.no_grad():
        expected = module(image).numpy()
    (got,) = session.run([OUTPUT_NAME], {INPUT_NAME: image.numpy()})
    if got.shape != expected.shape:
        raise ExportError(f"{name}: onnxruntime gave {got.shape}, torch {expected.shape}")
    diff = float(np.abs(got - expected).max())
    if not diff <= _RELATIVE_TOLERANCE * max(1.0, float(np.abs(expected).max())):
        raise ExportError(f"{name}: onnxruntime and torch differ by {diff:.3g} (scale {np.abs(expected).max():.3g})")
    return diff


def _sidecar(request: ExportRequest, source: WeightSource, built: BuiltModel, size: tuple[int, int],
             diff: float, onnx_sha256: str) -> Sidecar:
    _, mean, std = _defaults(request.arch)
    norm = preprocessor_norm(source)
    if norm is not None:
        mean, std = norm
    info: dict[str, object] = {"model_id": built.model_id, "weights": source.label,
                               "weights_sha256": state_dict_sha256(built.library), **built.provenance}
    if source.kind == "random-init":
        info["seed"] = source.seed
    return Sidecar(arch=request.arch, vocabulary=built.vocabulary, classes=built.classes, input_size=size,
                   mean=tuple(mean), std=tuple(std), source=info, onnx_sha256=onnx_sha256, max_abs_diff=diff,
                   output=OUTPUT_NAME, contract_version=CONTRACT_VERSION)


def export_vfm(request: ExportRequest) -> ExportResult:
    """Export, check and write ``request.out`` and its sidecar (see the module docstring).

    Raises:
        ExportError: bad request, weights missing, of another architecture or unreachable, export failed.
        ModelContractError: the exported file does not fit the contract.
    """
    start = time.perf_counter()
    if request.arch not in ARCHS:
        raise ExportError(f"unknown --arch {request.arch!r}; known: {list(ARCHS)}")
    if request.tiny and not request.random_init:
        raise ExportError("--tiny applies to --random-init only (pretrained weights fix their own sizes)")
    size = request.input_size or _defaults(request.arch)[0]
    if len(size) != 2 or min(size) < 16:
        raise ExportError(f"--input-size must be HxW with both sides >= 16, got {size}")
    source = resolve_source(request.weights, request.random_init, request.seed)
    out = Path(request.out)
    if out.suffix != ".onnx":
        raise ExportError(f"--out {out} must end in .onnx (the sidecar goes beside it as {out.name}.json)")
    built = _build(request, source, size)
    out.parent.mkdir(parents=True, exist_ok=True)
    side = sidecar_path(out)
    # The model is published first (the inner context exits first), then its sidecar.
    with atomic_path(side) as tmp_side, atomic_path(out) as tmp_model:
        export_onnx(built.module, size, tmp_model)
        diff = check_exported(tmp_model, built.module, size, len(built.vocabulary), name=out)
        sidecar = _sidecar(request, source, built, size, diff, file_sha256(tmp_model))
        tmp_side.write_text(sidecar.to_json(), encoding="utf-8")
    if sidecar.random_init:
        logger.warning("%s holds RANDOM-INIT weights (seed %s): its classes mean nothing", out, request.seed)
    logger.info("exported %s (%d channels, %s) and %s; torch vs onnxruntime max |diff| %.3g",
                out, len(built.vocabulary), size, side, diff)
    return ExportResult(out, side, sidecar, time.perf_counter() - start)
