"""docs/SHARDS.md is generated from the specs, and its recipe runs against a written output directory."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from superflow.schemas import ALL_SPECS, FRAMES, MANIFEST, SHARD, TableSpec, open_group, read_table
from superflow.schemas.document import REGENERATE, render
from superflow.synth.random_shards import write_synthetic_output

DOC = Path(__file__).resolve().parents[2] / "docs" / "SHARDS.md"


def test_committed_document_is_up_to_date() -> None:
    committed = DOC.read_text() if DOC.exists() else ""
    if committed != render():
        pytest.fail(f"docs/SHARDS.md is out of date with superflow.schemas; regenerate it with: {REGENERATE}")


def test_document_names_every_spec_column_and_array() -> None:
    text = render()
    for spec in ALL_SPECS:
        assert f"{spec.id} v{spec.version}" in text
        if isinstance(spec, TableSpec):
            names = [c.name for c in spec.columns]
        else:
            names = [a.name for _, a in spec.arrays()]
        for name in names:
            assert f"| `{name}` |" in text, (spec.id, name)


def test_module_runs_as_a_script() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "superflow.schemas.document"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert out.stdout == render()


def test_recipe_runs_and_reads_the_right_sample(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    written = write_synthetic_output(tmp_path / "out", rng, shards=2)["shards"][0]
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", render(), flags=re.DOTALL)
    assert len(blocks) == 2
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/SHARDS.md", "exec"), namespace)  # noqa: S102 - the point of the test
    # The recipe picks the first ok frame: sample 0 of shard 0.
    o = written["points/offsets"]
    np.testing.assert_array_equal(namespace["xyz"], written["points/xyz"][o[0] : o[1]])
    m = written["superpixels/offsets"]
    np.testing.assert_array_equal(namespace["pooled"], written["features/pooled"][m[0] : m[1]])
    np.testing.assert_array_equal(namespace["global_from_lidar"], written["calib/global_from_lidar"][0])
    np.testing.assert_array_equal(namespace["cam_from_lidar"], written["calib/cam_from_lidar"][0])
    np.testing.assert_array_equal(namespace["lower"], written["points/xyz"].min(axis=0))
    assert int(namespace["points_per_shard"]["shards/shard-00000.zarr"]) == int(o[-1])
    assert namespace["schema_id"] == "superflow.frames"


def test_synthetic_output_is_consistent(tmp_path: Path, rng: np.random.Generator) -> None:
    out = write_synthetic_output(tmp_path, rng, shards=2, samples_per_shard=4)
    frames = read_table(tmp_path / FRAMES.path, FRAMES)
    assert frames.num_rows == 8 and read_table(tmp_path / MANIFEST.path, MANIFEST).num_rows == 8
    row = frames.slice(5, 1).to_pylist()[0]  # shard 1, sample 1
    assert (row["shard"], row["index_in_shard"]) == ("shards/shard-00001.zarr", 1)
    assert row["prev_sample_token"] == "sample-00001-000" and row["next_sample_token"] == "sample-00001-002"
    shard = open_group(tmp_path / row["shard"], SHARD)
    assert shard.attrs["sample_tokens"][1] == row["sample_token"]
    offsets = out["shards"][1]["points/offsets"]
    assert row["num_points"] == offsets[2] - offsets[1]
    assert frames["prev_sample_token"][0].as_py() is None
