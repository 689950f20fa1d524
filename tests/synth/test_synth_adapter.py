"""The synthetic world's adapter (`superflow.synth.adapter`): the nuScenes adapter's records plus the
world's per-camera annotation maps, on the session's tiny world.

Known answers: the maps it returns are the world's own class maps (through the world's own 32 -> 16 class table)
and object ids, read with `ground_truth.load_camera_gt`; its records, scans and name are the nuScenes
adapter's; the production nuScenes adapter has no `camera_truth`, so `synthetic_gt` is refused there.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.datasets.catalog import ADAPTERS, adapter_entry, adapter_names, open_adapter
from superflow.pipeline.run.dataset_inputs import camera_truth_of
from superflow.synth.adapter import SyntheticAdapter
from superflow.synth.categories import RAW_TO_16
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC
from superflow.synth.ground_truth import GT_FOLDER, camera_gt_paths, load_camera_gt
from superflow.schemas.errors import ConfigError
from tests.conftest import TinyWorld
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file


def _adapter(world: TinyWorld) -> SyntheticAdapter:
    return SyntheticAdapter(world.dataroot, world.version, num_sweeps=2)


def test_synthetic_adapter_meets_the_contract_and_its_maps_are_the_worlds(tiny_world: TinyWorld) -> None:
    adapter = _adapter(tiny_world)
    check_adapter(adapter, max_samples=2)  # camera_truth included: it is a CameraTruthAdapter
    nuscenes = open_adapter(adapter_entry("nuscenes"), str(tiny_world.dataroot), tiny_world.version, num_sweeps=2)
    token = adapter.scenes()[0].sample_tokens[1]
    record = adapter.record(token)
    assert adapter.name == nuscenes.name == f"nuscenes/{tiny_world.version}"
    assert record.lidar_path == nuscenes.record(token).lidar_path
    np.testing.assert_array_equal(adapter.scan(record).label, nuscenes.scan(record).label)
    for camera in record.cameras[:2]:
        truth = adapter.camera_truth(camera)
        gt = load_camera_gt(tiny_world.dataroot, tiny_world.version, camera.sample_data_token)
        np.testing.assert_array_equal(truth.class_map, RAW_TO_16[gt.raw_class].astype(np.int16))
        np.testing.assert_array_equal(truth.instance, gt.instance.astype(np.int32))
        assert truth.class_map.max() > 0 and truth.instance.max() > 0


def test_its_stamp_covers_the_annotation_maps(tiny_world: TinyWorld, tmp_path: Path) -> None:
    root = tmp_path / "world"
    shutil.copytree(tiny_world.dataroot, root)  # the stamp check touches files
    adapter = SyntheticAdapter(root, tiny_world.version, num_sweeps=2)
    token = adapter.scenes()[0].sample_tokens[0]
    camera = adapter.record(token).cameras[3]
    class_png, instance_png, _ = camera_gt_paths(root, tiny_world.version, camera.sample_data_token)
    check_stamp_follows_file(adapter, token, class_png)
    check_stamp_follows_file(adapter, token, instance_png)
    nuscenes = open_adapter(adapter_entry("nuscenes"), str(root), tiny_world.version, num_sweeps=2)
    before = nuscenes.input_stamp(token)
    check_stamp_follows_file(adapter, token, class_png)
    assert nuscenes.input_stamp(token) == before  # the production adapter knows nothing of the maps


def test_a_plain_nuscenes_dataroot_is_not_a_synthetic_world(tiny_world: TinyWorld, tmp_path: Path) -> None:
    root = tmp_path / "plain"
    shutil.copytree(tiny_world.dataroot, root, ignore=shutil.ignore_patterns(GT_FOLDER))
    with pytest.raises(MissingTableError, match="not a synthetic world"):
        SyntheticAdapter(root, tiny_world.version, num_sweeps=2)
    nuscenes = open_adapter(adapter_entry("nuscenes"), str(root), tiny_world.version, num_sweeps=2)
    assert not hasattr(nuscenes, "camera_truth")
    with pytest.raises(DataFileError, match="no per-camera annotation maps.*--dataset synthetic"):
        camera_truth_of(nuscenes)


def test_the_synthetic_entry_lives_outside_the_production_catalog(tiny_world: TinyWorld) -> None:
    assert "synthetic" not in adapter_names(ADAPTERS) and adapter_names(ALL_ADAPTERS) == (*adapter_names(ADAPTERS), "synthetic")
    opened = open_adapter(SYNTHETIC, str(tiny_world.dataroot), tiny_world.version, num_sweeps=2)
    assert isinstance(opened, SyntheticAdapter)
    with pytest.raises(ConfigError, match="no splits"):
        open_adapter(SYNTHETIC, str(tiny_world.dataroot), tiny_world.version, split="train")
