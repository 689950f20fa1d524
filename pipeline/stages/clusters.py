"""Dataset-level step `clusters`: k-means on teacher patch features, fitted once per dataset (its pure
core; reading images and the artifact's file live in `superflow.pipeline.run.clusters`).

What `superpixels.backend=feature_clusters` needs before any image can be labelled: centres that mean
the same thing in every image. `run_preprocess` calls `prepare_clusters` before the per-unit graph
runs (see `pipeline/run/graph.py`):

1. The recipe is fingerprinted from what determines the fit: step name and version, the config slice
   (`CLUSTERS_CONFIG_KEYS`: cameras, `superpixels.feature_clusters`, `features.teacher` without its
   device), the dataset (name, version, sweeps) and the sampled (keyframe, camera) images.
2. `OUT/clusters/clusters.npz` is reused when it stores that fingerprint; otherwise it is refitted and
   replaced atomically (hidden temporary, then rename): a killed fit leaves the old file or none.
3. The artifact reaches the superpixels stage inside its `segmenter` input, whose fingerprint covers
   the recipe: refit with another k, seed, sample or teacher, and superpixels and everything
   downstream become stale. For other backends there is no recipe.

The artifact: `format` "superflow.feature-clusters", `format_version` 1, `centroids` (k, E) float32
and a JSON `meta` (fingerprint, teacher name, k, images and patches fitted on, iterations, inertia,
fit seconds). Another format or version is refused with the command that refits it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from superflow.pipeline.dag.fingerprint import config_slice, digest
from superflow.pipeline.base.errors import StageError
from superflow.pipeline.superpixels.settings import FeatureClustersConfig
from superflow.pipeline.superpixels.kmeans import fit_kmeans

if TYPE_CHECKING:  # torch is imported where a fit runs
    from superflow.pipeline.teachers.base import Teacher

STEP_NAME = "clusters"
STEP_VERSION = 1
CLUSTERS_CONFIG_KEYS = ("dataset.cameras", "superpixels.feature_clusters", "features.teacher")
CLUSTERS_FORMAT = "superflow.feature-clusters"
CLUSTERS_FORMAT_VERSION = 1
_BATCH = 6


@dataclass(frozen=True)
class ClusterModel:
    """A fitted clusters artifact: (k, E) float32 centres and what produced them (`meta`)."""

    centroids: np.ndarray
    meta: dict[str, Any]

    @property
    def fingerprint(self) -> str:
        return str(self.meta["fingerprint"])


def sample_images(items: Sequence[tuple[str, str]], count: int, seed: int) -> list[tuple[str, str]]:
    """`count` of the (sample token, camera) `items` drawn without replacement, seeded, in item order."""
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(len(items), size=min(count, len(items)), replace=False))
    return [items[i] for i in chosen]


def clusters_fingerprint(config: Any, dataset_salt: str, sample: Sequence[tuple[str, str]]) -> str:
    """The recipe's fingerprint: the step, its `CLUSTERS_CONFIG_KEYS` slice (the teacher's device does
    not change the fit, so it is left out), the dataset and the sampled images."""
    values = config_slice(config, CLUSTERS_CONFIG_KEYS, stage=STEP_NAME)
    values["features.teacher"] = dataclasses.replace(values["features.teacher"], device="")
    return digest({"step": STEP_NAME, "version": STEP_VERSION, "dataset": dataset_salt, "config": values,
                   "sample": [list(item) for item in sample]})


def fit_clusters(teacher: Teacher, images: Sequence[np.ndarray], config: FeatureClustersConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """k-means on `patches_per_image` L2-normalised patch features of each image (seeded).

    Returns:
        ((k, E) float32 centres, meta: images, patches, iterations, inertia, fit_s).
    """
    from superflow.pipeline.superpixels.clusters import patch_features

    config.check()
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    rows: list[np.ndarray] = []
    for start in range(0, len(images), _BATCH):
        for feature in patch_features(teacher, images[start:start + _BATCH]):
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
