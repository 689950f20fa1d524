"""Superpixel backends (image -> `SuperpixelResult`) and their quality measures.

Backends, chosen by name in `SuperpixelConfig.backend`:
    "slic": scikit-image SLIC on the full image with SLidR's parameters (the reference);
    "slic_fast": coarse-to-fine SLIC, same parameters, ~25x faster on one core at higher boundary
        recall and ASA (benchmarks/bench_superpixels.py);
    "onnx": a segmentation model exported to ONNX (semantic superpixels; contract in onnx_backend);
    "feature_clusters": label-free semantic superpixels, the clusters of the teacher's patch features
        (k-means fitted once per dataset by the pipeline's `clusters` step; see clusters.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from superflow.pipeline.errors import SuperpixelError
from superflow.pipeline.superpixels.clusters import FeatureClustersBackend, FeatureClustersConfig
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
        feature_clusters: k-means settings of the "feature_clusters" backend (its teacher is
            `features.teacher`).
    """

    backend: str = "slic_fast"
    slic: SlicConfig = SlicConfig()
    slic_fast: FastSlicConfig = FastSlicConfig()
    onnx: OnnxConfig | None = None
    feature_clusters: FeatureClustersConfig = FeatureClustersConfig()


def _make_onnx(config: SuperpixelConfig) -> SuperpixelBackend:
    if config.onnx is None:
        raise SuperpixelError("backend 'onnx' needs superpixels.onnx.model_path (and text_embeddings for embeddings)")
    return OnnxBackend(config.onnx)


def _make_feature_clusters(config: SuperpixelConfig) -> SuperpixelBackend:
    # The centres are a dataset-level artifact, not a config value: the superpixels stage builds
    # FeatureClustersBackend(teacher, centroids) from its "clusters" input.
    raise SuperpixelError("backend 'feature_clusters' is built from the dataset's fitted clusters: run it through "
                          "`superflow-pipeline run ... superpixels.backend=feature_clusters`, or in code build "
                          "FeatureClustersBackend(teacher, centroids)")


BACKENDS: dict[str, Callable[[SuperpixelConfig], SuperpixelBackend]] = {
    "slic": lambda config: SlicBackend(config.slic),
    "slic_fast": lambda config: FastSlicBackend(config.slic_fast),
    "onnx": _make_onnx,
    "feature_clusters": _make_feature_clusters,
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
    "FeatureClustersBackend",
    "FeatureClustersConfig",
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
