"""Superpixel backends (image -> `SuperpixelResult`) and their quality measures.

Backends, chosen by name in `SuperpixelConfig.backend`:
    "slic": scikit-image SLIC on the full image with SLidR's parameters (the reference);
    "slic_fast": coarse-to-fine SLIC, same parameters, ~25x faster on one core at higher boundary
        recall and ASA (benchmarks/bench_superpixels.py);
    "onnx": a segmentation model exported to ONNX (semantic superpixels; contract in onnx_backend).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from superflow.pipeline.errors import SuperpixelError
from superflow.pipeline.superpixels.onnx_backend import OnnxBackend, OnnxConfig
from superflow.pipeline.superpixels.result import SuperpixelBackend, SuperpixelResult, result_from_labels
from superflow.pipeline.superpixels.slic import (
    FastSlicBackend,
    FastSlicConfig,
    SlicBackend,
    SlicConfig,
    slic_fast,
    slic_reference,
)


@dataclass(frozen=True)
class SuperpixelConfig:
    """The superpixel stage's slice of the config.

    Attributes:
        backend: one of `BACKENDS`.
        slic: parameters of the "slic" reference.
        slic_fast: parameters of the "slic_fast" path (its own `slic` field holds the SLIC ones).
        onnx: model settings, required when backend == "onnx".
    """

    backend: str = "slic_fast"
    slic: SlicConfig = SlicConfig()
    slic_fast: FastSlicConfig = FastSlicConfig()
    onnx: OnnxConfig | None = None


def _make_onnx(config: SuperpixelConfig) -> SuperpixelBackend:
    if config.onnx is None:
        raise SuperpixelError("backend 'onnx' needs superpixels.onnx.model_path (and text_embeddings for embeddings)")
    return OnnxBackend(config.onnx)


BACKENDS: dict[str, Callable[[SuperpixelConfig], SuperpixelBackend]] = {
    "slic": lambda config: SlicBackend(config.slic),
    "slic_fast": lambda config: FastSlicBackend(config.slic_fast),
    "onnx": _make_onnx,
}


def make_backend(config: SuperpixelConfig) -> SuperpixelBackend:
    """Build the backend named by `config.backend`; an unknown name raises with the known ones."""
    try:
        factory = BACKENDS[config.backend]
    except KeyError:
        raise SuperpixelError(f"unknown superpixel backend {config.backend!r}; known: {sorted(BACKENDS)}") from None
    return factory(config)


__all__ = [
    "BACKENDS",
    "FastSlicBackend",
    "FastSlicConfig",
    "OnnxBackend",
    "OnnxConfig",
    "SlicBackend",
    "SlicConfig",
    "SuperpixelBackend",
    "SuperpixelConfig",
    "SuperpixelResult",
    "make_backend",
    "result_from_labels",
    "slic_fast",
    "slic_reference",
]
