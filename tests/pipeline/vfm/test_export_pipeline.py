"""An exported model end to end: `superflow-pipeline run` with only its path, then pretraining on the shards.

The model is the tiny random-init SegFormer (labelled so in its sidecar): the shards' classes mean
nothing, but they are semantic (shared by every view and time step), so all four objectives train.
"""

from __future__ import annotations

import csv
import os
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.run.graph import STORED_TYPES
from superflow.pipeline.run.preprocess import WORK_DIR, open_dataset, plan_units
from superflow.pipeline.run.settings import PipelineConfig
from superflow.pipeline.tools.inspect import describe_output
from superflow.schemas.config import resolve_config
from superflow.trainer.cli import main as train_main
from tests.pipeline.run_helpers import cli_args, invoke, read_shard
from tests.trainer.pretrain.pretrain_helpers import tiny_args

pytestmark = pytest.mark.slow  # export (~40 s, shared) + pipeline + 2 pretraining steps

REPO = Path(__file__).resolve().parents[3]


def test_run_with_only_the_model_path_writes_semantic_shards_that_pretrain(
    segformer_export: tuple[Path, str], tiny_world: object, tmp_path: Path
) -> None:
    model = segformer_export[0]
    out = tmp_path / "shards"
    result = invoke(cli_args(tiny_world, out, "superpixels.backend=onnx", f"superpixels.onnx.model_path={model}"))
    assert result.exit_code == 0, result.output
    frames = pq.read_table(out / "frames.parquet").to_pylist()
    assert frames and {row["superpixel_backend"] for row in frames} == {"onnx"}
    arrays, _ = read_shard(sorted((out / "shards").glob("*.zarr"))[0])
    camera = next(v for k, v in arrays.items() if k.endswith("camera") and "superpixel" in k)
    class_ids = next(v for k, v in arrays.items() if k.endswith("class_id"))
    assert (camera == -1).all()  # semantic: every id shared by the six views
    assert class_ids.min() >= 0 and class_ids.max() <= 16 and np.unique(class_ids).size == 17
    assert "WARNING: the superpixel model is RANDOM-INIT (seed 0)" in describe_output(out)

    run = tmp_path / "run"
    trained = CliRunner().invoke(train_main, ["pretrain", "--data", str(out), "--out", str(run),
                                              *tiny_args("run.max_steps=2")], catch_exceptions=False)
    assert trained.exit_code == 0, trained.output
    with (run / "metrics.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    for term in ("spatial", "d2s", "itl", "ctl"):
        assert rows and all(row[f"loss_{term}"] not in ("", "nan") for row in rows), term
    assert (run / "backbone.pt").is_file()


def test_make_preprocess_maps_vfm_to_the_two_overrides() -> None:
    dry = subprocess.run(["make", "-n", "-C", str(REPO), "preprocess", "DATASET=nuscenes", "DATAROOT=/d",
                          "VERSION=v1.0-mini", "VFM=/models/vfm.onnx"], capture_output=True, text=True, check=True)
    line = next(x for x in dry.stdout.splitlines() if "superflow-pipeline run" in x)
    assert "superpixels.backend=onnx superpixels.onnx.model_path=/models/vfm.onnx" in line


def test_a_re_exported_model_re_runs_superpixels_and_not_projection(
    segformer_export: tuple[Path, str], tiny_world: object, tmp_path: Path
) -> None:
    model = tmp_path / "vfm.onnx"
    model.write_bytes(segformer_export[0].read_bytes())
    sidecar = segformer_export[0].with_name(segformer_export[0].name + ".json")
    (tmp_path / "vfm.onnx.json").write_bytes(sidecar.read_bytes())
    out = tmp_path / "shards"
    # Kept: the re-run reuses the projection's stored output instead of recomputing what a release deleted.
    args = cli_args(tiny_world, out, "--keep-intermediates", "superpixels.backend=onnx",
                    f"superpixels.onnx.model_path={model}")
    assert invoke(args).exit_code == 0
    store = ArtifactStore(out / WORK_DIR, types=STORED_TYPES)
    config = resolve_config(PipelineConfig, out / "config.yaml", [])
    unit = plan_units(config, open_dataset(config))[0].unit_id

    def finished(stage: str) -> float:
        return store.read_sidecar(stage, unit).finished_at

    before = {stage: finished(stage) for stage in ("project", "superpixels", "features")}
    stat = model.stat()
    os.utime(model, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # the same path, exported again
    assert invoke(args).exit_code == 0
    assert finished("project") == before["project"]
    assert finished("superpixels") > before["superpixels"]
    assert finished("features") > before["features"]  # downstream of the new superpixels
