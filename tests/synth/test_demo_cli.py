"""`superflow-pipeline demo` on a very small world with the label-free backend and a `--set` override."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.clusters import read_cluster_model
from tests.pipeline.run_helpers import invoke


@pytest.mark.slow
def test_demo_runs_feature_clusters_with_overrides(tmp_path: Path) -> None:
    result = invoke(["demo", "--workdir", str(tmp_path), "--workers", "1", "--keyframes", "2",
                     "--image-size", "96x54", "--azimuth-steps", "90", "--superpixels", "feature_clusters",
                     "--set", "superpixels.feature_clusters.k=4", "--set", "superpixels.feature_clusters.sample_images=6",
                     "--set", "features.teacher.input_size=[56,112]"])
    assert result.exit_code == 0, result.output
    assert read_cluster_model(ArtifactStore(tmp_path / "shards" / "work")).centroids.shape[0] == 4
    shard = zarr.open_group(str(tmp_path / "shards" / "shards" / "shard-00000.zarr"), mode="r")
    assert np.all(np.diff(shard["superpixels/offsets"][:]) == 4)
    bad = invoke(["demo", "--workdir", str(tmp_path / "other"), "--set", "superpixels.nope=1"])
    assert bad.exit_code != 0 and "nope" in bad.output
    assert not (tmp_path / "other" / "world").exists()  # refused before generating the default world
