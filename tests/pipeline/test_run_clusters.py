"""End to end on the tiny world: `feature_clusters` fits its k-means once per dataset (the `clusters`
dataset-level step), writes semantic shards with k shared ids, reuses the fit while the recipe holds and
refits when k changes; `unify.view_consistency=false` keeps per-camera instances."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr

from superflow.pipeline.stages.clusters import CLUSTERS_FILE, read_cluster_model
from superflow.pipeline.validate import validate_output
from tests.pipeline.run_helpers import run_sync

CLUSTERS = ("superpixels.backend=feature_clusters", "superpixels.feature_clusters.k=6",
            "superpixels.feature_clusters.sample_images=10", "superpixels.feature_clusters.patches_per_image=64")

pytestmark = pytest.mark.slow


def _shard(out: Path) -> zarr.Group:
    return zarr.open_group(str(out / "shards" / "shard-00000.zarr"), mode="r")


def test_feature_clusters_fit_once_write_semantic_shards_and_refit_on_k(tiny_world, tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_sync(tiny_world, out, *CLUSTERS)
    assert first.summary.ok and first.frames_written
    model = read_cluster_model(out / CLUSTERS_FILE)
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

    fitted_at = (out / CLUSTERS_FILE).stat().st_mtime_ns
    again = run_sync(tiny_world, out, *CLUSTERS)
    assert all(s.units_run == 0 for s in again.summary.stages)
    assert (out / CLUSTERS_FILE).stat().st_mtime_ns == fitted_at  # reused, not refitted

    refit = run_sync(tiny_world, out, *CLUSTERS, "superpixels.feature_clusters.k=5")
    assert read_cluster_model(out / CLUSTERS_FILE).centroids.shape == (5, 64)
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
