"""The `feature_clusters` backend: label-free semantic superpixels from k-means on teacher patch features.

No segmentation model: the frozen 2D teacher (DINOv2 for real use, the demo CNN in tests) is run on a
sample of the dataset's images, its dense patch features are L2-normalised per patch and clustered
once per dataset by k-means (`fit_clusters` here, `kmeans.py`; the run's dataset-level step `clusters`,
`pipeline/run/clusters.py`, samples the images, fingerprints the recipe and stores the centres).
Each pixel of an image then takes the cluster of its *upsampled* patch feature, and instances are the
8-connected components of each cluster. Cluster ids mean the same thing in every view and at every time
step, so they are classes: the shards are semantic with `num_classes = k` and the temporal objectives
apply.

The assignment is exact and cheap: with unit patch features f and centres c_j, the nearest centre of
a bilinearly interpolated feature f~ = sum_i w_i f_i (weights summing to 1) maximises
s_j(f~) = 2 c_j . f~ - |c_j|^2, which is affine in f~, so s_j(f~) = sum_i w_i s_j(f_i): scoring the k
centres at patch resolution and upsampling the k score maps (`cluster_map`) gives the
same class map as upsampling the D-dim features, without the D x H x W buffer. (The interpolated
feature itself is not re-normalised, as with `cosine_scores`.)
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch

from superflow.pipeline.base.errors import StageError, SuperpixelError
from superflow.pipeline.superpixels.kmeans import fit_kmeans
from superflow.pipeline.superpixels.result import SuperpixelResult, check_image, result_from_labels
from superflow.pipeline.superpixels.semantic import components_per_class, upsampled_argmax
from superflow.pipeline.superpixels.settings import FeatureClustersConfig
from superflow.pipeline.teachers.base import Teacher

logger = logging.getLogger(__name__)

BACKEND_NAME = "feature_clusters"
_EPS = 1e-12
_FIT_BATCH = 6  # images per teacher batch while fitting


def patch_features(teacher: Teacher, images_rgb: Sequence[np.ndarray]) -> np.ndarray:
    """The teacher's dense patch features of `images_rgb`, each patch L2-normalised.

    Returns:
        (B, E, h, w) float32, h = input height / stride, w = input width / stride.
    """
    if not images_rgb:
        raise SuperpixelError("patch_features needs at least one image")
    for image in images_rgb:
        check_image(image)
    with torch.no_grad():
        features = teacher(torch.stack([teacher.preprocess(image) for image in images_rgb])).cpu()
    return normalized_patches(features)


def normalized_patches(feature_maps: torch.Tensor | np.ndarray) -> np.ndarray:
    """(B, E, h, w) teacher feature maps with each patch L2-normalised, as float32 numpy."""
    features = torch.as_tensor(feature_maps)
    features = features / features.norm(dim=1, keepdim=True).clamp_min(_EPS)
    return features.numpy().astype(np.float32, copy=False)


def centroid_scores(features: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """(k, h, w) float32 scores 2 c_j . f - |c_j|^2 of one image's (E, h, w) patch features; the
    argmax over j is the nearest centre, and the scores are affine in f (see the module docstring)."""
    if features.ndim != 3 or centroids.ndim != 2 or features.shape[0] != centroids.shape[1]:
        raise SuperpixelError(f"patch features (E, h, w) {features.shape} and centroids (k, E) {centroids.shape} "
                              "must share E: the clusters were fitted with another teacher; re-run the pipeline")
    dim, h, w = features.shape
    c = centroids.astype(np.float32)
    scores = 2.0 * (c @ features.reshape(dim, h * w)) - (c * c).sum(axis=1, keepdims=True)
    return scores.reshape(-1, h, w)


def cluster_map(scores: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W) int16 argmax of the bilinearly upsampled (k, h, w) scores, ties to the lower cluster.

    The same map as `semantic.upsampled_argmax`, one score plane at a time: no (H, W, k) buffer, and
    about 2x faster at k = 16 on a 1600x900 image (one thread).
    """
    if scores.ndim != 3 or min(scores.shape) < 1:
        raise SuperpixelError(f"cluster scores must be (k, h, w) with k, h, w >= 1, got {scores.shape}")
    if scores.shape[0] > int(np.iinfo(np.int16).max):
        return upsampled_argmax(scores, height, width)
    planes = np.ascontiguousarray(scores, dtype=np.float32)
    best = cv2.resize(planes[0], (width, height), interpolation=cv2.INTER_LINEAR)
    classes = np.zeros((height, width), dtype=np.int16)
    for j in range(1, planes.shape[0]):
        plane = cv2.resize(planes[j], (width, height), interpolation=cv2.INTER_LINEAR)
        better = plane > best
        np.copyto(best, plane, where=better)
        classes[better] = j
    return classes


def cluster_result(features: np.ndarray, centroids: np.ndarray, height: int, width: int) -> SuperpixelResult:
    """One image's semantic superpixels: class = cluster of the upsampled patch feature, instances =
    8-connected components per class."""
    class_map = cluster_map(centroid_scores(features, centroids), height, width)
    return result_from_labels(components_per_class(class_map), class_map)


@dataclass(frozen=True)
class FeatureClustersBackend:
    """The backend Protocol over a teacher and fitted centres (built by the superpixels stage from the
    dataset's fitted clusters, the run's step `pipeline/run/clusters.py`)."""

    teacher: Teacher
    centroids: np.ndarray  # (k, E) float32

    name = BACKEND_NAME
    semantic = True

    @property
    def num_classes(self) -> int:
        return int(self.centroids.shape[0])

    def __call__(self, image_rgb: np.ndarray) -> SuperpixelResult:
        return self.batch([image_rgb])[0]

    def batch(self, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]:
        """All of a sample's cameras in one teacher forward pass."""
        return self.from_maps(patch_features(self.teacher, images_rgb), images_rgb)

    def from_maps(self, features: np.ndarray, images_rgb: Sequence[np.ndarray]) -> list[SuperpixelResult]:
        """The same from the teacher's (normalised) patch features of the images, already computed."""
        return [cluster_result(f, self.centroids, image.shape[0], image.shape[1])
                for f, image in zip(features, images_rgb)]


def sample_images(items: Sequence[tuple[str, str]], count: int, seed: int) -> list[tuple[str, str]]:
    """`count` of the (sample token, camera) `items` drawn without replacement, seeded, in item order."""
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(len(items), size=min(count, len(items)), replace=False))
    return [items[i] for i in chosen]


def fit_clusters(teacher: Teacher, images: Sequence[np.ndarray], config: FeatureClustersConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """k-means on `patches_per_image` L2-normalised patch features of each image (seeded).

    Returns:
        ((k, E) float32 centres, meta: images, patches, iterations, inertia, fit_s).
    """
    config.check()
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    rows: list[np.ndarray] = []
    for start in range(0, len(images), _FIT_BATCH):
        for feature in patch_features(teacher, images[start:start + _FIT_BATCH]):
            flat = feature.reshape(feature.shape[0], -1).T
            take = rng.choice(flat.shape[0], size=min(config.patches_per_image, flat.shape[0]), replace=False)
            rows.append(flat[np.sort(take)])
    if not rows:
        raise StageError("feature_clusters: no image to fit the clusters on; check the dataset's camera images")
    points = np.concatenate(rows)
    fit = fit_kmeans(points, config.k, seed=config.seed, max_iter=config.max_iter, tol=config.tol)
    meta = {"images": len(images), "patches": int(points.shape[0]), "iterations": fit.iterations,
            "inertia": fit.inertia, "fit_s": round(time.perf_counter() - started, 3)}
    return fit.centroids, meta
