"""The dataset-level steps' I/O: bringing `OUT/clusters/clusters.npz` up to date before the unit graph.

`prepare_clusters` samples the images to fit on, fingerprints the recipe (`stages/clusters.py`),
reuses the artifact when it stores that recipe and refits it otherwise, reading the images through the
run's input side (`superflow.pipeline.run.dataset_inputs`). The artifact is written atomically (hidden temporary,
then rename): a killed fit leaves the old file or none. Its format: `format`
"superflow.feature-clusters", `format_version` 1, `centroids` (k, E) float32 and a JSON `meta`.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.dag import WorkUnit
from superflow.pipeline.base.errors import StageError
from superflow.pipeline.run.dataset_inputs import DatasetInputs
from superflow.pipeline.stages.clusters import (
    CLUSTERS_FORMAT,
    CLUSTERS_FORMAT_VERSION,
    STEP_VERSION,
    ClusterModel,
    clusters_fingerprint,
    fit_clusters,
    sample_images,
)
from superflow.pipeline.superpixels.settings import FEATURE_CLUSTERS, FeatureClustersConfig
from superflow.schemas.atomic import atomic_write, stale_temporaries
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)

CLUSTERS_FILE = Path("clusters") / "clusters.npz"


@dataclass(frozen=True)
class ClustersRecipe:
    """Where the run's fitted clusters are and the recipe they must have been fitted with (path None:
    the backend needs none)."""

    path: str | None
    recipe: str


def write_cluster_model(path: Path, model: ClusterModel) -> None:
    """Write the artifact atomically (`superflow.schemas.atomic`), after deleting what a fit killed
    mid-write left beside it."""
    if path.parent.is_dir():
        for stale in stale_temporaries(path.parent):
            stale.unlink(missing_ok=True)
    meta = dict(model.meta, format=CLUSTERS_FORMAT, format_version=CLUSTERS_FORMAT_VERSION)
    atomic_write(path, lambda handle: np.savez(handle, centroids=model.centroids.astype(np.float32),
                                               meta=np.array(json.dumps(meta, sort_keys=True))))


def read_cluster_model(path: Path) -> ClusterModel:
    """Read and check an artifact. Raises StageError naming the file and how to refit it."""
    refit = "delete it and re-run `superflow-pipeline run ... superpixels.backend=feature_clusters` to refit"
    try:
        with np.load(path, allow_pickle=False) as data:
            centroids = np.asarray(data["centroids"])
            meta = json.loads(str(data["meta"]))
    except FileNotFoundError:
        raise StageError(f"{path}: the feature_clusters artifact is missing; re-run `superflow-pipeline run` "
                         "with superpixels.backend=feature_clusters to fit it") from None
    except (OSError, KeyError, ValueError) as err:
        raise StageError(f"{path}: not a readable feature_clusters artifact ({err}); {refit}") from None
    if meta.get("format") != CLUSTERS_FORMAT or meta.get("format_version") != CLUSTERS_FORMAT_VERSION:
        raise StageError(f"{path}: format {meta.get('format')!r} version {meta.get('format_version')!r}, expected "
                         f"{CLUSTERS_FORMAT!r} version {CLUSTERS_FORMAT_VERSION}; {refit}")
    if centroids.ndim != 2 or centroids.dtype != np.float32 or centroids.shape[0] != meta.get("k"):
        raise StageError(f"{path}: centroids {centroids.shape} {centroids.dtype} do not match k={meta.get('k')}; {refit}")
    return ClusterModel(centroids=centroids, meta=meta)


def load_centroids(path: str, recipe: str) -> np.ndarray:
    """The (k, E) centres of the artifact at `path`, which must have been fitted for `recipe`."""
    model = read_cluster_model(Path(path))
    if model.fingerprint != recipe:
        raise StageError(f"{path} was fitted for another recipe than this run's; re-run the pipeline to refit it")
    return model.centroids


def prepare_clusters(config: Any, out: Path, units: Sequence[WorkUnit], dataset: DatasetInputs, *,
                     fit: bool = True) -> ClustersRecipe:
    """Bring `OUT/clusters/clusters.npz` up to date (when `fit` and the backend needs it). `units` are all
    the dataset's units (before `--limit`), so a limited run fits the same clusters as a full one."""
    if config.superpixels.backend != FEATURE_CLUSTERS:
        return ClustersRecipe(path=None, recipe="")
    settings: FeatureClustersConfig = config.superpixels.feature_clusters
    settings.check()
    items = [(token, channel) for unit in units for token in unit.samples for channel in config.dataset.cameras]
    sample = sample_images(items, settings.sample_images, settings.seed)
    recipe = clusters_fingerprint(config, dataset.salt(), sample)
    path = out / CLUSTERS_FILE
    if fit and not _up_to_date(path, recipe):
        _fit_and_write(config, dataset, sample, recipe, path)
    return ClustersRecipe(path=str(path), recipe=recipe)


def _up_to_date(path: Path, recipe: str) -> bool:
    if not path.is_file():
        return False
    try:
        return read_cluster_model(path).fingerprint == recipe
    except StageError as err:
        logger.warning("refitting the clusters: %s", err)
        return False


def _fit_and_write(config: Any, dataset: DatasetInputs, sample: Sequence[tuple[str, str]], recipe: str, path: Path) -> None:
    from superflow.pipeline.teachers.catalog import build_teacher

    images: list[np.ndarray] = []
    for token, channel in sample:
        try:
            images.append(dataset.camera_image(token, channel))
        except SuperFlowError as err:  # one bad image does not stop the fit
            logger.warning("clusters: skipping image %s/%s: %s", token, channel, err)
    teacher = build_teacher(config.features.teacher)
    centroids, meta = fit_clusters(teacher, images, config.superpixels.feature_clusters)
    meta.update(fingerprint=recipe, teacher=teacher.name, k=int(centroids.shape[0]), step_version=STEP_VERSION)
    write_cluster_model(path, ClusterModel(centroids=centroids, meta=meta))
    logger.info("clusters: k=%d fitted on %d images (%d patches) in %.1f s -> %s",
                meta["k"], meta["images"], meta["patches"], meta["fit_s"], path)
