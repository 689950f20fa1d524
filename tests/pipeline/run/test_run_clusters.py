"""End to end on the tiny world: `feature_clusters` fits its k-means once per dataset (the `clusters`
dataset-level step), writes semantic shards with k shared ids, reuses the fit while the recipe holds and
refits when k changes; view consistency rewrites the cluster maps where views overlap, and
`unify.view_consistency=false` keeps per-camera instances."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.clusters import DATASET_UNIT, STEP_NAME, read_cluster_model
from superflow.pipeline.run.graph import STORED_TYPES
from superflow.pipeline.base.projection import pixel_of
from superflow.pipeline.stages.unify import assign_superpoints, superpixel_table
from superflow.pipeline.superpixels.view_consistency import with_instance_classes
from superflow.pipeline.tools.validate import validate_output
from tests.pipeline.run_helpers import run_sync

CLUSTERS = ("superpixels.backend=feature_clusters", "superpixels.feature_clusters.k=6",
            "superpixels.feature_clusters.sample_images=10", "superpixels.feature_clusters.patches_per_image=64")

pytestmark = pytest.mark.slow


def _shard(out: Path) -> zarr.Group:
    return zarr.open_group(str(out / "shards" / "shard-00000.zarr"), mode="r")


def test_feature_clusters_fit_once_write_semantic_shards_and_refit_on_k(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_sync(tiny_world, out, *CLUSTERS, keep_intermediates=True)  # kept: stage reuse on a refit
    assert first.summary.ok and first.frames_written
    store = ArtifactStore(out / "work", types=STORED_TYPES)
    model = read_cluster_model(store)
    assert model.centroids.shape == (6, 64) and model.meta["teacher"] == "demo-random-init"
    assert model.meta["images"] == 10 and model.meta["patches"] == 640
    shard = _shard(out)
    offsets = shard["superpixels/offsets"][:]
    assert np.all(np.diff(offsets) == 6)  # one id per cluster in every sample: semantic, shared over time
    assert np.all(shard["superpixels/camera"][:] == -1)
    assert shard["superpixels/class_id"][:].tolist() == list(range(6)) * (len(offsets) - 1)
    superpoint = shard["points/superpoint"][:]
    assert superpoint.max() < 6 and (superpoint >= 0).mean() > 0.2
    assert set(pq.read_table(out / "frames.parquet").column("superpixel_backend").to_pylist()) == {"feature_clusters"}
    assert validate_output(out).ok

    fitted_at = store.data_path(STEP_NAME, DATASET_UNIT).stat().st_mtime_ns
    again = run_sync(tiny_world, out, *CLUSTERS, keep_intermediates=True)
    assert all(s.units_run == 0 for s in again.summary.stages)
    assert store.data_path(STEP_NAME, DATASET_UNIT).stat().st_mtime_ns == fitted_at  # reused, not refitted

    refit = run_sync(tiny_world, out, *CLUSTERS, "superpixels.feature_clusters.k=5", keep_intermediates=True)
    assert read_cluster_model(store).centroids.shape == (5, 64)
    assert refit.summary.stage("superpixels").units_run == 1 and refit.summary.stage("write").units_run == 1
    assert refit.summary.stage("calibrate").units_run == 0 and refit.summary.stage("project").units_run == 0
    assert np.all(np.diff(_shard(out)["superpixels/offsets"][:]) == 5)


def test_view_consistency_off_keeps_cluster_instances_per_camera(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = run_sync(tiny_world, out, *CLUSTERS, "unify.view_consistency=false")
    assert result.summary.ok
    shard = _shard(out)
    camera = shard["superpixels/camera"][:]
    assert camera.min() == 0 and camera.max() == 5  # per-camera instances, each with its cluster id
    assert shard["superpixels/class_id"][:].max() < 6


def _disagreeing_points(results, pairs) -> int:
    """Points whose cameras see them in instances of different classes."""
    rows, cols = pixel_of(pairs.uv)
    classes = np.array([results[c].class_map[r, k] for c, r, k in zip(pairs.camera, rows, cols)], np.int64)
    seen: dict[int, set[int]] = {}
    for point, cls in zip(pairs.point_index.tolist(), classes.tolist()):
        seen.setdefault(point, set()).add(cls)
    return sum(len(v) > 1 for v in seen.values())


def test_view_consistency_rewrites_cluster_maps_where_views_overlap(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run_sync(tiny_world, out, *CLUSTERS, keep_intermediates=True).summary.ok  # the stage outputs are read
    store = ArtifactStore(out / "work", types=STORED_TYPES)
    unit = next(p.stem for p in (out / "work" / "stages" / "unify").glob("*.json"))
    superpixels = store.read_outputs("superpixels", unit)["superpixels"]
    superpoints = store.read_outputs("unify", unit)["superpoints"]
    pairs_all = store.read_outputs("project", unit)["pairs"]
    before = after = 0
    for token, entry in superpoints.items():
        results = list(superpixels[token].results)
        pairs = pairs_all[token]
        aligned = with_instance_classes(results, [ids.astype(np.int16) for ids in entry.segment_superpixel])
        before += _disagreeing_points(results, pairs)
        after += _disagreeing_points(aligned, pairs)
        # Every keyframe point seen by a camera carries the class of its largest instance in the aligned maps.
        table = superpixel_table(aligned, semantic=True, num_classes=6)
        n = entry.superpoint.shape[0]
        np.testing.assert_array_equal(entry.superpoint, assign_superpoints(n, pairs, aligned, table))
        np.testing.assert_array_equal(entry.table.pixel_count, table.pixel_count)
    assert before > 0 and after < before
