"""Dataset-level step `clusters`: k-means on teacher patch features, fitted once per dataset.

What `superpixels.backend=feature_clusters` needs before any image can be labelled: centres that mean
the same thing in every image. `run_preprocess` calls `prepare_clusters` before the per-unit graph
runs (see `pipeline/graph.py`):

1. The recipe is fingerprinted from what determines the fit: step name and version, the config slice
   (`CLUSTERS_CONFIG_KEYS`: cameras, `superpixels.feature_clusters`, `features.teacher` without its
   device), the dataset (name, version, sweeps) and the sampled (keyframe, camera) images.
2. `OUT/clusters/clusters.npz` is reused when it stores that fingerprint; otherwise it is refitted and
   replaced atomically (hidden temporary, fsync, rename): a killed fit leaves the old file or none.
3. The artifact enters the unit graph as the external input "clusters", whose fingerprint is the
   recipe's: refit with another k, seed, sample or teacher, and superpixels and everything downstream
   become stale. For other backends the input is empty with a constant fingerprint.

The artifact: `format` "superflow.feature-clusters", `format_version` 1, `centroids` (k, E) float32
and a JSON `meta` (fingerprint, teacher name, k, images and patches fitted on, iterations, inertia,
fit seconds). Another format or version is refused with the command that refits it.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from superflow.pipeline.dag import ExternalInput, WorkUnit
from superflow.pipeline.dag.fingerprint import config_slice, digest
from superflow.pipeline.datasets.nuscenes import read_image
from superflow.pipeline.errors import StageError
from superflow.pipeline.superpixels.clusters import BACKEND_NAME, FeatureClustersConfig, patch_features
from superflow.pipeline.superpixels.kmeans import fit_kmeans
from superflow.pipeline.teachers.base import Teacher
from superflow.pipeline.teachers.catalog import TeacherConfig
from superflow.schemas.errors import SuperFlowError

logger = logging.getLogger(__name__)

STEP_NAME = "clusters"
STEP_VERSION = 1
CLUSTERS_CONFIG_KEYS = ("dataset.cameras", "superpixels.feature_clusters", "features.teacher")
CLUSTERS_FORMAT = "superflow.feature-clusters"
CLUSTERS_FORMAT_VERSION = 1
CLUSTERS_FILE = Path("clusters") / "clusters.npz"
UNUSED_FINGERPRINT = "unused"  # the "clusters" input of backends that need no clusters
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


def write_cluster_model(path: Path, model: ClusterModel) -> None:
    """Write the artifact atomically: a hidden temporary sibling, fsync, then rename over `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".tmp-*-{path.name}"):  # left by a fit killed mid-write
        stale.unlink(missing_ok=True)
    tmp = path.with_name(f".tmp-{uuid.uuid4().hex}-{path.name}")
    meta = dict(model.meta, format=CLUSTERS_FORMAT, format_version=CLUSTERS_FORMAT_VERSION)
    try:
        with tmp.open("wb") as handle:
            np.savez(handle, centroids=model.centroids.astype(np.float32), meta=np.array(json.dumps(meta, sort_keys=True)))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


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


@dataclass(frozen=True)
class ClustersSource:
    """The external input "clusters" of the unit graph: `load(unit)` gives the fitted model (or None for
    backends without clusters) and the teacher config to run; picklable, it travels to the workers."""

    path: str | None
    recipe: str
    teacher: TeacherConfig | None

    def load(self, unit: WorkUnit) -> tuple[ClusterModel, TeacherConfig] | None:
        if self.path is None or self.teacher is None:
            return None
        model = read_cluster_model(Path(self.path))
        if model.fingerprint != self.recipe:
            raise StageError(f"{self.path} was fitted for another recipe than this run's; re-run the pipeline to refit it")
        return model, self.teacher

    def fingerprint(self, unit: WorkUnit) -> str:
        return self.recipe


def prepare_clusters(config: Any, out: Path, units: Sequence[WorkUnit], *, dataset_salt: str,
                     fit: bool = True) -> ExternalInput:
    """Bring `OUT/clusters/clusters.npz` up to date (when `fit` and the backend needs it) and return the
    "clusters" external input. `units` are all the dataset's units (before `--limit`), so a limited run
    fits the same clusters as a full one."""
    if config.superpixels.backend != BACKEND_NAME:
        source = ClustersSource(path=None, recipe=UNUSED_FINGERPRINT, teacher=None)
        return ExternalInput(load=source.load, fingerprint=source.fingerprint)
    settings: FeatureClustersConfig = config.superpixels.feature_clusters
    settings.check()
    from superflow.pipeline.sources import DatasetSource  # the adapter, only where a fit may read images

    reader = DatasetSource(config.dataset, config.sweeps.num_sweeps).reader()
    items = [(token, channel) for unit in units for token in unit.samples for channel in config.dataset.cameras]
    sample = sample_images(items, settings.sample_images, settings.seed)
    recipe = clusters_fingerprint(config, dataset_salt, sample)
    path = out / CLUSTERS_FILE
    source = ClustersSource(path=str(path), recipe=recipe, teacher=config.features.teacher)
    if fit and not _up_to_date(path, recipe):
        _fit_and_write(config, reader, sample, recipe, path)
    return ExternalInput(load=source.load, fingerprint=source.fingerprint)


def _up_to_date(path: Path, recipe: str) -> bool:
    if not path.is_file():
        return False
    try:
        return read_cluster_model(path).fingerprint == recipe
    except StageError as err:
        logger.warning("refitting the clusters: %s", err)
        return False


def _fit_and_write(config: Any, reader: Any, sample: Sequence[tuple[str, str]], recipe: str, path: Path) -> None:
    from superflow.pipeline.teachers.catalog import build_teacher

    images: list[np.ndarray] = []
    for token, channel in sample:
        try:
            camera = next(c for c in reader.keyframe(token).cameras if c.channel == channel)
            images.append(read_image(camera.image_path, width=camera.width, height=camera.height))
        except (SuperFlowError, StopIteration) as err:  # one bad image does not stop the fit
            logger.warning("clusters: skipping image %s/%s: %s", token, channel, err or "no such camera")
    teacher = build_teacher(config.features.teacher)
    centroids, meta = fit_clusters(teacher, images, config.superpixels.feature_clusters)
    meta.update(fingerprint=recipe, teacher=teacher.name, k=int(centroids.shape[0]), step_version=STEP_VERSION)
    write_cluster_model(path, ClusterModel(centroids=centroids, meta=meta))
    logger.info("clusters: k=%d fitted on %d images (%d patches) in %.1f s -> %s",
                meta["k"], meta["images"], meta["patches"], meta["fit_s"], path)
