"""The downstream reader (scans and shard folders), validation scenes and the label-splits file."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch

from superflow.schemas import CLASS_NAMES as NUSCENES_CLASSES
from superflow.schemas.errors import ConfigError
from superflow.trainer.data.config import AugmentConfig
from superflow.trainer.downstream.batching import collate_scans
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.selection import select_scans, validation_scenes
from superflow.trainer.errors import TrainerError
from superflow.synth.semantic_shards import write_semantic_output
from tests.trainer.downstream.helpers import CLASS_NAMES, EGO_STEP_M


def test_scans_folder_reads_back(scans_master: Path) -> None:
    index = load_scan_index(scans_master)
    assert index.schema_id == "superflow.scans"
    assert index.class_names == CLASS_NAMES and index.num_classes == 3
    assert index.scenes() == ["scene-0000", "scene-0001"]
    first, middle, last = index.scans[:3]
    assert (first.prev_token, first.next_token) == (None, middle.token)
    assert (last.prev_token, last.next_token) == (middle.token, None)
    reader = ScanReader(index)
    a, b = reader.read(first.token), reader.read(middle.token)
    assert a.xyz.shape == (400, 3) and a.xyz.dtype == np.float32 and a.label.dtype == np.uint8
    assert set(np.unique(a.label)) <= {0, 1, 2, 3} and (a.label == 0).any()
    # The static world: both scans hold the same global points, the ego moved EGO_STEP_M along x.
    np.testing.assert_allclose(b.global_from_lidar[0, 3] - a.global_from_lidar[0, 3], EGO_STEP_M)
    np.testing.assert_allclose(a.xyz[:, 0] - b.xyz[:, 0], EGO_STEP_M, atol=1e-5)


def test_one_reader_serves_shard_folders(tmp_path: Path) -> None:
    root = write_semantic_output(tmp_path / "shards", shards=2, samples_per_shard=3, points_per_sample=50,
                                 sweeps=1, num_classes=4, feature_dim=4)
    index = load_scan_index(root)
    assert index.schema_id == "superflow.shard" and index.class_names == NUSCENES_CLASSES
    assert index.teacher == "demo-random-init"
    scan = ScanReader(index).read(index.scans[4].token)
    assert scan.xyz.shape == (50, 3) and scan.label.min() >= 1
    assert scan.global_from_lidar.shape == (4, 4)


def test_missing_folder_names_the_commands(tmp_path: Path) -> None:
    with pytest.raises(Exception, match="superflow-pipeline scans"):
        load_scan_index(tmp_path)


def test_validation_defaults_to_the_last_scene_and_checks_names(scans_master: Path) -> None:
    index = load_scan_index(scans_master)
    assert validation_scenes(index, ()) == ("scene-0001",)
    assert validation_scenes(index, ["scene-0000"]) == ("scene-0000",)
    with pytest.raises(ConfigError, match="unknown scenes"):
        validation_scenes(index, ["scene-9999"])


def test_split_file_is_written_once_and_reused(scans_dir: Path) -> None:
    # The scene_nested rule (nuScenes' under data.portion_rule=auto; named here, the folder is not nuScenes).
    index = load_scan_index(scans_dir)
    split = scans_dir / "label_splits.json"
    select = partial(select_scans, rule="scene_nested")
    first = select(index, val_scenes=(), fraction=0.25, split_file=split)
    assert first.rule == "scene_nested" and first.split_file == split
    assert [r.scene for r in first.val] == ["scene-0001"] * 3
    assert {r.scene for r in first.universe} == {"scene-0000"} and len(first.train) == 1
    written = split.read_text()
    stamp = split.stat().st_mtime_ns
    again = select(index, val_scenes=(), fraction=0.25, split_file=split)
    assert [r.token for r in again.train] == [r.token for r in first.train]
    assert split.stat().st_mtime_ns == stamp and split.read_text() == written  # reused, not rewritten
    full = select(index, val_scenes=(), fraction=1.0, split_file=split)
    assert len(full.train) == 3 and set(json.loads(written)["splits"]) >= {"0.01", "0.25", "1.0"}
    # Another validation scene is another training universe: the stored splits must not be reused.
    with pytest.raises(TrainerError, match="drawn from"):
        select(index, val_scenes=("scene-0000",), fraction=0.25, split_file=split)


def test_holding_out_every_scene_is_refused(scans_dir: Path) -> None:
    index = load_scan_index(scans_dir)
    with pytest.raises(ConfigError, match="no scene to train on"):
        select_scans(index, val_scenes=("scene-0000", "scene-0001"), fraction=1.0,
                     split_file=scans_dir / "splits.json")


def test_training_augmentation_moves_points_but_keeps_their_labels(scans_master: Path) -> None:
    index = load_scan_index(scans_master)
    reader = ScanReader(index)
    scans = [reader.read(index.scans[0].token), reader.read(index.scans[1].token)]
    plain = collate_scans(scans)
    moved = collate_scans(scans, augment=AugmentConfig(), rng=np.random.default_rng(3))
    assert moved.offsets.tolist() == plain.offsets.tolist() == [0, 400, 800]
    assert torch.equal(moved.label, plain.label) and torch.equal(moved.intensity, plain.intensity)
    assert not torch.allclose(moved.xyz, plain.xyz)
    # Rotation about z, flips and a scale in [0.95, 1.05]: heights and ranges scale by one factor per scan.
    for lo, hi in ((0, 400), (400, 800)):
        ratio = moved.xyz[lo:hi].norm(dim=1) / plain.xyz[lo:hi].norm(dim=1)
        assert float(ratio.min()) > 0.95 - 1e-4 and float(ratio.max()) < 1.05 + 1e-4
        assert float(ratio.max() - ratio.min()) < 1e-4
    assert torch.equal(plain.targets, plain.label - 1) and int((plain.targets == -1).sum()) == int((plain.label == 0).sum())
