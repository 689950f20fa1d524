"""`write_output_folder`: the frames and manifest tables of an output folder follow from its shards."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from superflow.schemas.index_tables import FRAMES, MANIFEST
from superflow.schemas.tables import read_table
from superflow.synth.random_shards import write_synthetic_output


def test_frames_and_manifest_follow_the_shards(tmp_path: Path) -> None:
    out = write_synthetic_output(tmp_path, np.random.default_rng(5), shards=2, samples_per_shard=3)
    frames = read_table(tmp_path / FRAMES.path, FRAMES).to_pydict()
    assert frames["shard"] == ["shards/shard-00000.zarr"] * 3 + ["shards/shard-00001.zarr"] * 3
    assert frames["index_in_shard"] == [0, 1, 2, 0, 1, 2]
    assert frames["scene_name"] == [f"scene-{i:04d}" for i in range(6)]
    # Neighbours never cross a shard.
    assert frames["prev_sample_token"][3] is None and frames["next_sample_token"][2] is None
    assert frames["next_sample_token"][0] == frames["sample_token"][1]
    for k, arrays in enumerate(out["shards"]):
        rows = slice(3 * k, 3 * k + 3)
        assert frames["num_points"][rows] == np.diff(arrays["points/offsets"]).tolist()
        assert frames["num_dense_points"][rows] == np.diff(arrays["dense/offsets"]).tolist()
        assert frames["timestamp_us"][rows] == arrays["calib/timestamp_us"].tolist()
    manifest = read_table(tmp_path / MANIFEST.path, MANIFEST).to_pydict()
    assert manifest["sample_token"] == frames["sample_token"] and manifest["shard"] == frames["shard"]
    assert set(manifest["status"]) == {"ok"} and set(manifest["stage"]) == {"write"}
