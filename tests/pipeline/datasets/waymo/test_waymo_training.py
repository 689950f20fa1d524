"""Both paths end to end on the synthetic Waymo download, through the command lines a user types:
`superflow-pipeline run --dataset waymo` writes training shards with the five cameras and the 22 classes
and `superflow-train pretrain` trains on them with all four objectives; the scans layout (labelled
frames only) is fine-tuned on 1% of its training scans, evaluated on the validation segment with the
22-class map and voting by the vehicle poses, and reported."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import zarr
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.datasets.waymo.adapter import CAMERA_CHANNELS, WaymoAdapter
from superflow.schemas import FRAMES, SHARD, open_group, read_table
from superflow.synth.waymo import SyntheticWaymo
from superflow.trainer.cli import main as train_main

PRETRAIN_TINY = ("model.backbone=minkunet18", "model.width_scale=0.125", "model.embed_dim=16", "data.batch_size=2",
                 "data.num_workers=0", "data.shuffle_buffer=4", "run.progress=false", "run.log_every=1")
DOWNSTREAM_TINY = ("model.backbone=minkunet18", "model.width_scale=0.125", "model.voxel_size=0.4",
                   "data.batch_size=2", "run.progress=false", "run.log_every=1", "run.device=cpu")


def _pipeline(*args: str) -> str:
    result = CliRunner().invoke(pipeline_main, ["run", "--dataset", "waymo", "--scheduler", "sync", "--no-progress",
                                                *args])
    assert result.exit_code == 0, result.output
    return result.output


def _train(*args: str) -> str:
    result = CliRunner().invoke(train_main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_pretraining_shards_and_pretrain_with_all_four_objectives(synthetic_waymo: SyntheticWaymo,
                                                                 tmp_path: Path) -> None:
    out = tmp_path / "shards"
    _pipeline("--dataroot", str(synthetic_waymo.root), "--out", str(out), "dataset.split=validation",
              "superpixels.backend=feature_clusters", "superpixels.feature_clusters.k=8")
    rows = read_table(out / "frames.parquet", FRAMES).to_pylist()
    adapter = WaymoAdapter(synthetic_waymo.root, split="validation")
    frames = [t for s in adapter.scenes() for t in s.sample_tokens]
    assert [r["sample_token"] for r in rows] == frames and all(r["status"] == "ok" for r in rows)
    group = open_group(out / rows[0]["shard"], SHARD)
    assert list(group.attrs["camera_channels"]) == list(CAMERA_CHANNELS) == ["FRONT", "FRONT_LEFT", "FRONT_RIGHT",
                                                                               "SIDE_LEFT", "SIDE_RIGHT"]
    assert list(group.attrs["class_names"]) == list(adapter.class_names) and len(adapter.class_names) == 22
    assert group["calib/intrinsics"].shape[1:] == (5, 3, 3) and group["calib/image_size"].shape[1:] == (5, 2)
    cameras = np.asarray(group["pairs/camera"][:])
    assert set(np.unique(cameras).tolist()) == set(range(5))  # every camera sees some point
    labels = np.asarray(group["points/label"][:])
    assert labels.max() <= 22 and np.unique(labels[labels > 0]).size > 3
    assert "FRONT" in (out / "config.yaml").read_text()  # the resolved cameras, recorded
    run = tmp_path / "pretrain"
    said = _train("pretrain", "--data", str(out), "--out", str(run), *PRETRAIN_TINY, "run.max_steps=2")
    summary = said.strip().splitlines()[-1]
    assert summary.startswith("pretrained 2 steps") and all(f"{o} " in summary for o in ("spatial", "d2s", "itl", "ctl"))
    assert (run / "backbone.pt").is_file()


def test_downstream_finetune_evaluate_report_with_the_22_classes(synthetic_waymo: SyntheticWaymo,
                                                                tmp_path: Path) -> None:
    scans = tmp_path / "scans"
    said = _pipeline("--dataroot", str(synthetic_waymo.root), "--out", str(scans), "output.layout=scans")
    assert "sample(s) without labels skipped" in said
    (validation,) = synthetic_waymo.segments["validation"]
    run = tmp_path / "ft-1"
    said = _train("finetune", "--data", str(scans), "--out", str(run), "--init", "random", "--fraction", "0.01",
                  *DOWNSTREAM_TINY, "optim.epochs=1", f"data.val_scenes=[{validation}]")
    assert "finetune: 1 steps on 1 scans" in said
    said = _train("evaluate", "--data", str(scans), "--model", str(run / "model.pt"), "--device", "cpu")
    assert "mIoU with temporal voting (sigma 0.3 m)" in said
    doc = json.loads((run / "eval.json").read_text())
    assert doc["class_names"] == list(WaymoAdapter(synthetic_waymo.root).class_names)
    assert doc["class_names"][0] == "car" and doc["class_names"][-1] == "sidewalk" and len(doc["class_names"]) == 22
    assert doc["val_scenes"] == [validation] and doc["num_scans"] == 2  # the segment's two labelled frames
    group = zarr.open_group(scans / read_table(scans / "frames.parquet", FRAMES).to_pylist()[0]["shard"], mode="r")
    assert len(group.attrs["class_names"]) == 22
    said = _train("report", "--runs", str(run), "--out", str(tmp_path / "report"))
    lines = said.splitlines()
    header = [c.strip() for c in next(line for line in lines if line.startswith("| Method")).strip("|").split("|")]
    row = [c.strip() for c in next(line for line in lines if line.startswith("| Random init")).strip("|").split("|")]
    plain, voted = doc["without_voting"]["miou"], doc["with_voting"]["miou"]
    assert row[header.index("Waymo 1%")] == f"{100 * plain:.2f} / {100 * voted:.2f}"  # Table 2's Waymo column
