"""The dataset-level step `clusters`: k-means on teacher patch features, fitted once per dataset for
`superpixels.backend=feature_clusters`, and kept in the engine's store.

What the backend needs before any image can be labelled: centres that mean the same thing in every
image. `run_preprocess` calls `prepare_clusters` before the unit graph when the run computes a
consumer of the step (`graph.CLUSTERS`):

1. The recipe is fingerprinted from what determines the fit: the step's name and version, its config
   slice (`CLUSTERS_CONFIG_KEYS`: cameras, `superpixels.feature_clusters`, `features.teacher` without
   its device), the dataset (name, version, split, sweeps) and the sampled (keyframe, camera) images,
   drawn from every unit, so a `--limit` run fits what a full run fits.
2. The fit is stored as the engine stores a stage's output (`superflow.pipeline.dag.store`):
   `OUT/work/stages/clusters/dataset.npz` holds a `ClusterModel` and its sidecar `dataset.json` has the
   recipe as its fingerprint. It is reused while the recipe holds and the file reads back, refitted
   otherwise, and written atomically: a killed fit leaves the old fit or none.
3. The centres reach the superpixels stage inside its `segmenter` input (`model_inputs.py`), whose
   fingerprint covers the recipe: refit with another k, seed, sample or teacher, and superpixels and
   everything downstream become stale. For other backends there is no recipe.

The pure fit (`fit_clusters`, `sample_images`) is `superflow.pipeline.superpixels.clusters`.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.dag import ArtifactStore, Sidecar, WorkUnit
from superflow.pipeline.dag.codec import read_tree
from superflow.pipeline.dag.fingerprint import canonical, config_slice, digest
from superflow.pipeline.run.dataset_inputs import DatasetInputs
from superflow.pipeline.superpixels.settings import FEATURE_CLUSTERS, FeatureClustersConfig
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)

STEP_NAME = "clusters"
STEP_VERSION = 2
CLUSTERS_CONFIG_KEYS = ("dataset.cameras", "superpixels.feature_clusters", "features.teacher")
DATASET_UNIT = "dataset"  # the store's "unit" of a dataset-level step
_REFIT = "re-run `superflow-pipeline run ... superpixels.backend=feature_clusters` to refit it"


@dataclass(frozen=True)
class ClusterModel:
    """A fitted clusters model: (k, E) float32 centres and what produced them (`meta`: fingerprint,
    teacher, k, images and patches fitted on, iterations, inertia, fit seconds, step version)."""

    centroids: np.ndarray
    meta: dict[str, Any]

    @property
    def fingerprint(self) -> str:
        return str(self.meta["fingerprint"])


@dataclass(frozen=True)
class ClustersRecipe:
    """Where the run's store is and the recipe its clusters must have been fitted with (`store` None:
    the backend needs none)."""

    store: str | None
    recipe: str


def clusters_slice(config: Any) -> dict[str, Any]:
    """The step's config slice; the teacher's device does not change the fit, so it is left out."""
    values = config_slice(config, CLUSTERS_CONFIG_KEYS, stage=STEP_NAME)
    values["features.teacher"] = dataclasses.replace(values["features.teacher"], device="")
    return values


def clusters_fingerprint(config: Any, dataset_salt: str, sample: Sequence[tuple[str, str]]) -> str:
    """The recipe's fingerprint: the step, its config slice, the dataset and the sampled images."""
    return digest({"step": STEP_NAME, "version": STEP_VERSION, "dataset": dataset_salt, "config": clusters_slice(config),
                   "sample": [list(item) for item in sample]})


def _fits_store(store: ArtifactStore) -> ArtifactStore:
    """`store` as the step reads and writes it: its one stored type is `ClusterModel`."""
    return dataclasses.replace(store, types=(ClusterModel,))


def read_cluster_model(store: ArtifactStore, recipe: str | None = None) -> ClusterModel:
    """The stored fit (fitted for `recipe`, when given). Raises StageError naming the file and the fix."""
    store = _fits_store(store)
    sidecar = store.read_sidecar(STEP_NAME, DATASET_UNIT)
    where = store.data_path(STEP_NAME, DATASET_UNIT)
    if sidecar is None or not sidecar.has_data:
        raise StageError(f"{where}: the feature_clusters fit is missing; {_REFIT}")
    if recipe is not None and sidecar.fingerprint != recipe:
        raise StageError(f"{where} was fitted for another recipe than this run's; {_REFIT}")
    try:
        model = read_tree(where, ["model"], types=(ClusterModel,))["model"]
    except SuperFlowError as err:
        raise StageError(f"{where}: not a readable feature_clusters fit ({err}); {_REFIT}") from None
    if not isinstance(model, ClusterModel) or model.centroids.ndim != 2 or model.centroids.dtype != np.float32:
        raise StageError(f"{where} does not hold (k, E) float32 centres; {_REFIT}")
    check_centres(model, where)
    return model


def check_centres(model: ClusterModel, where: Path | str) -> None:
    """StageError unless the fit can label an image: k >= 1 finite centres of E >= 1 values, each of norm
    at most 1 (a centre is a mean of unit-length patch features), not all the same, and its meta a
    mapping that names its fingerprint. NaN or huge centres (3e38) would give every pixel class 0."""
    centres, meta = model.centroids, model.meta
    if not isinstance(meta, dict) or not isinstance(meta.get("fingerprint"), str):
        raise StageError(f"{where}: the fit's meta is not a mapping naming its fingerprint (got {type(meta).__name__}); "
                         f"{_REFIT}")
    if min(centres.shape) < 1:
        raise StageError(f"{where}: the fit has {centres.shape[0]} centres of {centres.shape[1]} values; {_REFIT}")
    if not np.all(np.isfinite(centres)):
        raise StageError(f"{where}: {int((~np.isfinite(centres)).sum())} centre values are NaN or infinite; {_REFIT}")
    norms = np.linalg.norm(centres.astype(np.float64), axis=1)
    if norms.max() > 1.0 + 1e-3:
        raise StageError(f"{where}: a centre has norm {norms.max():.3g}, more than the 1 a mean of unit-length "
                         f"patch features can have; {_REFIT}")
    if centres.shape[0] > 1 and np.all(centres == centres[0]):
        raise StageError(f"{where}: all {centres.shape[0]} centres are the same, so every pixel gets one class; {_REFIT}")


def write_cluster_model(store: ArtifactStore, model: ClusterModel, *, config: Any = None, started_at: float = 0.0) -> None:
    """Store a fit as the step's output (atomically; the sidecar's fingerprint is `model.fingerprint`)."""
    store = _fits_store(store)
    store.write_outputs(STEP_NAME, DATASET_UNIT, {"model": model})
    store.write_sidecar(Sidecar(stage=STEP_NAME, unit=DATASET_UNIT, version=STEP_VERSION, fingerprint=model.fingerprint,
                                samples={}, has_data=True, config=config, started_at=started_at, finished_at=time.time(),
                                worker=f"{socket.gethostname()}:{os.getpid()}"))


def load_centroids(store_root: str, recipe: str) -> np.ndarray:
    """The (k, E) centres stored under `store_root`, which must have been fitted for `recipe`."""
    return read_cluster_model(ArtifactStore(Path(store_root)), recipe).centroids


def prepare_clusters(config: Any, store: ArtifactStore, units: Sequence[WorkUnit], dataset: DatasetInputs, *,
                     fit: bool = True) -> ClustersRecipe:
    """Bring the stored fit up to date (when `fit` and the backend needs one). `units` are all the
    dataset's units (before `--limit`), so a limited run fits the same clusters as a full one."""
    if config.superpixels.backend != FEATURE_CLUSTERS:
        return ClustersRecipe(store=None, recipe="")
    settings: FeatureClustersConfig = config.superpixels.feature_clusters
    settings.check()
    from superflow.pipeline.superpixels.clusters import sample_images

    items = [(token, channel) for unit in units for token in unit.samples for channel in config.dataset.cameras]
    sample = sample_images(items, settings.sample_images, settings.seed)
    recipe = clusters_fingerprint(config, dataset.salt(), sample)
    if fit and not _up_to_date(store, recipe):
        store.remove_temporaries(STEP_NAME)
        _fit_and_store(config, dataset, sample, recipe, store)
    return ClustersRecipe(store=str(store.root), recipe=recipe)


def _up_to_date(store: ArtifactStore, recipe: str) -> bool:
    if store.done(STEP_NAME, DATASET_UNIT, recipe) is None:
        return False
    try:
        read_cluster_model(store, recipe)
    except StageError as err:
        logger.warning("refitting the clusters: %s", err)
        return False
    return True


def _fit_and_store(config: Any, dataset: DatasetInputs, sample: Sequence[tuple[str, str]], recipe: str,
                   store: ArtifactStore) -> None:
    from superflow.pipeline.superpixels.clusters import fit_clusters
    from superflow.pipeline.teachers.catalog import build_teacher

    started = time.time()
    images: list[np.ndarray] = []
    for token, channel in sample:
        try:
            images.append(dataset.camera_image(token, channel))
        except SuperFlowError as err:  # one bad image does not stop the fit
            logger.warning("clusters: skipping image %s/%s: %s", token, channel, err)
    teacher = build_teacher(config.features.teacher)
    centroids, meta = fit_clusters(teacher, images, config.superpixels.feature_clusters)
    meta.update(fingerprint=recipe, teacher=teacher.name, k=int(centroids.shape[0]), step_version=STEP_VERSION)
    write_cluster_model(store, ClusterModel(centroids.astype(np.float32), meta), config=canonical(clusters_slice(config)),
                        started_at=started)
    logger.info("clusters: k=%d fitted on %d images (%d patches) in %.1f s -> %s", meta["k"], meta["images"],
                meta["patches"], meta["fit_s"], store.data_path(STEP_NAME, DATASET_UNIT))
