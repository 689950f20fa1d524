"""k-means, the cluster assignment of upsampled patch features, and the clusters artifact, on known answers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from superflow.pipeline.base.errors import StageError, SuperpixelError
from superflow.pipeline.dag import ArtifactStore, Sidecar
from superflow.pipeline.run.clusters import DATASET_UNIT, STEP_NAME, ClusterModel, read_cluster_model, write_cluster_model
from superflow.pipeline.superpixels.backends import BACKENDS, make_backend
from superflow.pipeline.superpixels.settings import FeatureClustersConfig, SuperpixelConfig
from superflow.pipeline.superpixels.clusters import (
    FeatureClustersBackend,
    centroid_scores,
    cluster_result,
    fit_clusters,
    patch_features,
    sample_images,
)
from superflow.pipeline.superpixels.kmeans import fit_kmeans, nearest_centroid
from superflow.pipeline.teachers.catalog import TeacherConfig, build_teacher


def _blobs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Three tight, far-apart 2-D blobs of 50, 30 and 20 points; returns (points, true labels)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    labels = np.repeat([0, 1, 2], [50, 30, 20])
    return centres[labels] + rng.normal(scale=0.1, size=(100, 2)), labels


def test_kmeans_recovers_separated_blobs_and_is_seeded() -> None:
    points, truth = _blobs()
    fit = fit_kmeans(points, 3, seed=1)
    labels, _ = nearest_centroid(points, fit.centroids)
    # The same partition as the truth, up to a renaming of the clusters.
    pairs = {(int(a), int(b)) for a, b in zip(truth, labels)}
    assert len(pairs) == 3 and len({b for _, b in pairs}) == 3
    for j in range(3):
        np.testing.assert_allclose(fit.centroids[j], points[labels == j].mean(axis=0), atol=1e-5)
    again = fit_kmeans(points, 3, seed=1)
    np.testing.assert_array_equal(fit.centroids, again.centroids)
    assert fit.centroids.dtype == np.float32 and fit.inertia < 100 * 2 * 0.1**2 * 3


def test_kmeans_refuses_too_few_points_and_non_finite_features() -> None:
    with pytest.raises(SuperpixelError, match="sample_images"):
        fit_kmeans(np.zeros((2, 3)), 3, seed=0)
    bad = np.zeros((5, 2))
    bad[0, 0] = np.nan
    with pytest.raises(SuperpixelError, match="non-finite"):
        fit_kmeans(bad, 2, seed=0)


def test_scores_at_patch_resolution_give_the_cluster_of_the_upsampled_feature() -> None:
    rng = np.random.default_rng(3)
    feats = rng.normal(size=(8, 5, 7)).astype(np.float32)
    feats /= np.linalg.norm(feats, axis=0, keepdims=True)
    centroids = rng.normal(size=(4, 8)).astype(np.float32)
    result = cluster_result(feats, centroids, 20, 28)
    # The reference: upsample the 8-dim features bilinearly, then take each pixel's nearest centre.
    up = F.interpolate(torch.from_numpy(feats)[None], size=(20, 28), mode="bilinear", align_corners=False)[0]
    pixels = up.numpy().reshape(8, -1).T
    nearest, _ = nearest_centroid(pixels, centroids)
    assert (result.class_map.ravel() == nearest).mean() > 0.995  # float rounding may flip a near tie
    assert result.semantic and np.array_equal(result.segment_class[result.segments], result.class_map)
    with pytest.raises(SuperpixelError, match="share E"):
        centroid_scores(feats, centroids[:, :5])


def test_instances_are_connected_components_of_each_cluster() -> None:
    # Two unit features: the left and right thirds are cluster 0, the middle cluster 1.
    feats = np.zeros((2, 1, 3), np.float32)
    feats[0, 0, [0, 2]] = 1.0
    feats[1, 0, 1] = 1.0
    centroids = np.eye(2, dtype=np.float32)
    result = cluster_result(feats, centroids, 4, 30)
    assert result.class_map[:, 0].tolist() == [0] * 4 and result.class_map[:, 15].tolist() == [1] * 4
    assert result.n_segments == 3 and sorted(result.segment_class.tolist()) == [0, 0, 1]


@pytest.fixture(scope="module")
def demo_teacher():
    return build_teacher(TeacherConfig(name="demo", input_size=(32, 64)))


def test_backend_runs_the_demo_teacher_with_shared_cluster_ids(demo_teacher) -> None:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, size=(36, 70, 3), dtype=np.uint8) for _ in range(3)]
    centroids, meta = fit_clusters(demo_teacher, images, FeatureClustersConfig(k=5, patches_per_image=20))
    assert centroids.shape == (5, demo_teacher.feature_dim) and meta["patches"] == 3 * 20
    backend = FeatureClustersBackend(demo_teacher, centroids)
    results = backend.batch(images)
    assert backend.semantic and backend.num_classes == 5 and len(results) == 3
    feats = patch_features(demo_teacher, images[:1])
    np.testing.assert_allclose(np.linalg.norm(feats, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(results[0].class_map, cluster_result(feats[0], centroids, 36, 70).class_map)
    assert all(r.class_map.max() < 5 and r.segments.shape == (36, 70) for r in results)
    # The same images and seed fit the same centres.
    again, _ = fit_clusters(demo_teacher, images, FeatureClustersConfig(k=5, patches_per_image=20))
    np.testing.assert_array_equal(centroids, again)


def test_config_checks_and_backend_listing() -> None:
    with pytest.raises(SuperpixelError, match="feature_clusters.k"):
        FeatureClustersConfig(k=1).check()
    assert "feature_clusters" in BACKENDS
    with pytest.raises(SuperpixelError, match="fitted clusters"):
        make_backend(SuperpixelConfig(backend="feature_clusters"))


def test_image_sample_is_seeded_and_in_item_order() -> None:
    items = [(f"t{i}", cam) for i in range(10) for cam in ("A", "B")]
    first = sample_images(items, 5, seed=4)
    assert first == sample_images(items, 5, seed=4) and len(set(first)) == 5
    assert first == sorted(first, key=items.index)
    assert sample_images(items, 50, seed=4) == items


def test_stored_fit_reads_back_and_bad_or_other_fits_are_refused(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "work")
    with pytest.raises(StageError, match="fit is missing.*refit"):
        read_cluster_model(store)
    model = ClusterModel(np.arange(6, dtype=np.float32).reshape(2, 3) / 10, {"fingerprint": "abc", "k": 2})
    write_cluster_model(store, model)
    back = read_cluster_model(store, "abc")
    np.testing.assert_array_equal(back.centroids, model.centroids)
    assert back.fingerprint == "abc" and store.done(STEP_NAME, DATASET_UNIT, "abc") is not None
    assert sorted(p.name for p in store.stage_dir(STEP_NAME).iterdir()) == ["dataset.json", "dataset.npz"]
    with pytest.raises(StageError, match="another recipe"):
        read_cluster_model(store, "xyz")
    store.data_path(STEP_NAME, DATASET_UNIT).write_bytes(b"not a zip")
    with pytest.raises(StageError, match="dataset.npz: not a readable feature_clusters fit.*refit"):
        read_cluster_model(store, "abc")
    write_cluster_model(store, ClusterModel(np.arange(6, dtype=np.int64).reshape(2, 3), {"fingerprint": "abc"}))
    with pytest.raises(StageError, match="float32 centres"):
        read_cluster_model(store, "abc")


def _store_fit(store: ArtifactStore, centres: np.ndarray, meta: object) -> None:
    """A stored fit as the step writes one, whatever its content (a damaged file, a tampered one)."""
    fits = dataclasses.replace(store, types=(ClusterModel,))
    fits.write_outputs(STEP_NAME, DATASET_UNIT, {"model": ClusterModel(centres, meta)})  # type: ignore[arg-type]
    store.write_sidecar(Sidecar(stage=STEP_NAME, unit=DATASET_UNIT, version=2, fingerprint="abc", samples={},
                                has_data=True))


UNIT = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]], dtype=np.float32)


@pytest.mark.parametrize("centres, meta, message", [
    (np.where(UNIT == 0, np.nan, UNIT).astype(np.float32), {"fingerprint": "abc"}, r"3 centre values are NaN or infinite"),
    (np.full((2, 3), 3e38, dtype=np.float32), {"fingerprint": "abc"}, r"a centre has norm 5.2e\+38, more than the 1"),
    (np.repeat(UNIT[:1], 2, axis=0), {"fingerprint": "abc"}, r"all 2 centres are the same"),
    (UNIT, ["fingerprint", "abc"], r"its ClusterModel.meta is a list, which does not fit the declared dict"),
    (UNIT, {"k": 2}, r"the fit's meta is not a mapping naming its fingerprint"),
    (np.zeros((0, 3), dtype=np.float32), {"fingerprint": "abc"}, r"the fit has 0 centres of 3 values"),
])
def test_a_damaged_fit_is_refused_naming_the_file_and_the_refit(tmp_path: Path, centres: np.ndarray, meta: object,
                                                                 message: str) -> None:
    store = ArtifactStore(tmp_path / "work")
    _store_fit(store, centres, meta)
    with pytest.raises(StageError, match=rf"dataset.npz: (.*)?({message}).*superpixels.backend=feature_clusters` to refit"):
        read_cluster_model(store, "abc")
    _store_fit(store, UNIT, {"fingerprint": "abc"})
    np.testing.assert_array_equal(read_cluster_model(store, "abc").centroids, UNIT)


def test_cluster_map_equals_the_semantic_upsampled_argmax() -> None:
    from superflow.pipeline.superpixels.clusters import cluster_map
    from superflow.pipeline.superpixels.semantic import upsampled_argmax

    rng = np.random.default_rng(5)
    scores = rng.normal(size=(7, 6, 9)).astype(np.float32)
    scores[3, 2, 4] = scores[1, 2, 4] = 10.0  # a tie: both take the lower cluster
    np.testing.assert_array_equal(cluster_map(scores, 31, 45), upsampled_argmax(scores, 31, 45))
    np.testing.assert_array_equal(cluster_map(scores[:1], 5, 5), np.zeros((5, 5), np.int16))


def test_recipe_fingerprint_covers_k_seed_sample_teacher_and_dataset_but_not_device() -> None:
    from superflow.pipeline.run.settings import PipelineConfig
    from superflow.pipeline.run.clusters import clusters_fingerprint
    from superflow.schemas.config import resolve_config

    def fp(*overrides: str, salt: str = "nuscenes:v1", sample=(("t0", "CAM_FRONT"),)) -> str:
        return clusters_fingerprint(resolve_config(PipelineConfig, None, overrides), salt, sample)

    base = fp()
    assert fp("features.teacher.device=cuda") == base
    changed = [fp("superpixels.feature_clusters.k=8"), fp("superpixels.feature_clusters.seed=1"),
               fp("superpixels.feature_clusters.sample_images=9"), fp("features.teacher.input_size=[56,112]"),
               fp("features.teacher.name=dinov2_vits14"), fp(salt="nuscenes:v2"),
               fp(sample=(("t1", "CAM_FRONT"),))]
    assert base not in changed and len(set(changed)) == len(changed)
    # Settings of other backends do not refit the clusters.
    assert fp("superpixels.slic_fast.slic.n_segments=100") == base
