"""Superpixel backends (image -> `SuperpixelResult`) and their quality measures.

Backends, chosen by name in `SuperpixelConfig.backend`:
    "slic": scikit-image SLIC on the full image with SLidR's parameters (the reference);
    "slic_fast": coarse-to-fine SLIC, same parameters, ~25x faster on one core at higher boundary
        recall and ASA (benchmarks/bench_superpixels.py);
    "onnx": a segmentation model exported to ONNX (semantic superpixels; contract in onnx_backend);
    "feature_clusters": label-free semantic superpixels, the clusters of the teacher's patch features
        (k-means fitted once per dataset by the pipeline's `clusters` step; see clusters.py);
    "synthetic_gt": a dataset's own per-camera annotation maps (the synthetic world's), an oracle.

The superpixels stage sees every backend as a `Segmenter` (`make_segmenter`): a sample's camera
images in, one result per camera out.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.errors import SuperpixelError
from superflow.pipeline.records import CameraImages
from superflow.pipeline.superpixels import ground_truth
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


@dataclass(frozen=True)
class ImageSegmenter:
    """A backend that segments the RGB images, all of a sample's cameras in one batch."""

    backend: Any  # a SuperpixelBackend

    @property
    def semantic(self) -> bool:
        return bool(self.backend.semantic)

    @property
    def num_classes(self) -> int:
        return int(getattr(self.backend, "num_classes", 0) or 0)

    def segment(self, images: CameraImages) -> list[SuperpixelResult]:
        return self.backend.batch(list(images.rgb))


@dataclass(frozen=True)
class TruthSegmenter:
    """`synthetic_gt`: superpixels from the cameras' annotation maps (`ground_truth.py`)."""

    semantic = True
    num_classes = ground_truth.NUM_CLASSES

    def segment(self, images: CameraImages) -> list[SuperpixelResult]:
        if images.truth is None:
            raise SuperpixelError("synthetic_gt needs the cameras' annotation maps, which were not loaded")
        return ground_truth.ground_truth_superpixels(images.truth)


# Every name `superpixels.backend` accepts.
BACKEND_NAMES = (*sorted(BACKENDS), ground_truth.BACKEND_NAME)


def reads_truth(config: SuperpixelConfig) -> bool:
    """Whether the backend reads the cameras' annotation maps instead of (only) their pixels."""
    return config.backend == ground_truth.BACKEND_NAME


def make_segmenter(config: SuperpixelConfig, *, teacher: Any = None, centroids: Any = None) -> ImageSegmenter | TruthSegmenter:
    """The backend named by `config.backend`, as the superpixels stage sees it. `feature_clusters`
    needs the teacher and the dataset's fitted centres (`pipeline/stages/clusters.py`)."""
    if config.backend == ground_truth.BACKEND_NAME:
        return TruthSegmenter()
    if config.backend == "feature_clusters":
        if teacher is None or centroids is None:
            raise SuperpixelError("feature_clusters: the dataset's clusters were not fitted; run the pipeline through run_preprocess")
        return ImageSegmenter(FeatureClustersBackend(teacher, centroids))
    return ImageSegmenter(make_backend(config))


def make_backend(config: SuperpixelConfig) -> SuperpixelBackend:
    """Build the backend named by `config.backend`; an unknown name raises with the known ones."""
    try:
        factory = BACKENDS[config.backend]
    except KeyError:
        raise SuperpixelError(f"unknown superpixel backend {config.backend!r}; known: {sorted(BACKENDS)}") from None
    return factory(config)


__all__ = [
    "BACKENDS",
    "BACKEND_NAMES",
    "ImageSegmenter",
    "TruthSegmenter",
    "make_segmenter",
    "reads_truth",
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
