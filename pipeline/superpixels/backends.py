"""The superpixel backends by name: `make_backend` (an image backend) and `make_segmenter` (any
backend as the superpixels stage sees it: a sample's camera images in, one result per camera out)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.base.errors import SuperpixelError
from superflow.pipeline.base.records import CameraImages
from superflow.pipeline.superpixels import ground_truth
from superflow.pipeline.superpixels.clusters import FeatureClustersBackend
from superflow.pipeline.superpixels.onnx_backend import OnnxBackend
from superflow.pipeline.superpixels.result import SuperpixelBackend, SuperpixelResult
from superflow.pipeline.superpixels.settings import SuperpixelConfig
from superflow.pipeline.superpixels.slic import FastSlicBackend, SlicBackend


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

    def segment(self, images: CameraImages, teacher_maps: Any = None) -> list[SuperpixelResult]:
        """`teacher_maps`: the teacher's (V, E, h, w) maps of these images, which feature_clusters reuses
        instead of running the teacher again (the others ignore them)."""
        if teacher_maps is not None and isinstance(self.backend, FeatureClustersBackend):
            from superflow.pipeline.superpixels.clusters import normalized_patches

            return self.backend.from_maps(normalized_patches(teacher_maps), list(images.rgb))
        return self.backend.batch(list(images.rgb))


@dataclass(frozen=True)
class TruthSegmenter:
    """`synthetic_gt`: superpixels from the cameras' annotation maps (`ground_truth.py`)."""

    semantic = True
    num_classes = ground_truth.NUM_CLASSES

    def segment(self, images: CameraImages, teacher_maps: Any = None) -> list[SuperpixelResult]:
        if images.truth is None:
            raise SuperpixelError("synthetic_gt needs the cameras' annotation maps, which were not loaded")
        return ground_truth.ground_truth_superpixels(images.truth)


def make_segmenter(config: SuperpixelConfig, *, teacher: Any = None, centroids: Any = None) -> ImageSegmenter | TruthSegmenter:
    """The backend named by `config.backend`, as the superpixels stage sees it. `feature_clusters`
    needs the teacher and the dataset's fitted centres (the run's step `pipeline/run/clusters.py`)."""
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
