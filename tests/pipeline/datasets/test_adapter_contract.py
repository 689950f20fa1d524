"""The adapter contract (`adapter_contract.check_adapter`) on the nuScenes and SemanticKITTI adapters.

Worlds: the session's tiny synthetic nuScenes world (1 scene, 5 keyframes; read-only, so the tests
that touch files copy it first) and a tiny synthetic SemanticKITTI (sequences 00 and 08, 3 scans each).
The check itself is tested too: a proxy that breaks one member at a time must fail it, with a message
naming that member.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from superflow.pipeline.datasets.catalog import adapter_entry, open_adapter
from superflow.pipeline.base.records import LidarScan, SceneRecord
from superflow.synth.kitti import write_synthetic_kitti
from tests.conftest import TinyWorld
from tests.pipeline.datasets.adapter_contract import (
    bump_mtime,
    check_adapter,
    check_stamp_follows_file,
    record_files,
)

NUM_SWEEPS = 2


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny synthetic SemanticKITTI (read-only: copy it to touch files)."""
    kitti = write_synthetic_kitti(tmp_path_factory.mktemp("contract_kitti"), sequences=("00", "08"),
                                  scans_per_sequence=3, azimuth_steps=90, beams=32)
    return kitti.root


def nuscenes(root: Path, version: str) -> Any:
    return open_adapter(adapter_entry("nuscenes"), str(root), version, num_sweeps=NUM_SWEEPS)


def kitti(root: Path) -> Any:
    return open_adapter(adapter_entry("semantickitti"), str(root), "")


def test_nuscenes_adapter_meets_the_contract(tiny_world: TinyWorld) -> None:
    adapter = nuscenes(tiny_world.dataroot, tiny_world.version)
    check_adapter(adapter, max_samples=5)
    # The check ran the loaders it was meant to: cameras and sweeps exist in this world.
    record = adapter.record(adapter.scenes()[0].sample_tokens[-1])
    assert adapter.has_cameras and len(record.cameras) == 6 and len(record.sweeps) == NUM_SWEEPS


def test_semantickitti_adapter_meets_the_contract(kitti_root: Path) -> None:
    adapter = kitti(kitti_root)
    check_adapter(adapter)
    assert [s.name for s in adapter.scenes()] == ["00", "08"]
    assert all(len(s.sample_tokens) == 3 for s in adapter.scenes())


def test_nuscenes_stamp_follows_every_file_of_the_record(tiny_world: TinyWorld, tmp_path: Path) -> None:
    root = tmp_path / "world"
    shutil.copytree(tiny_world.dataroot, root)
    adapter = nuscenes(root, tiny_world.version)
    tokens = adapter.scenes()[0].sample_tokens
    last = adapter.record(tokens[-1])
    files = record_files(last)
    assert len(files) == 1 + 1 + NUM_SWEEPS + 6  # LiDAR, lidarseg, sweeps, six images
    for path in files:
        check_stamp_follows_file(adapter, last.sample_token, path)
    # Touching the last keyframe's LiDAR file leaves the first keyframe's stamp alone (it never reads it).
    first_before = adapter.input_stamp(tokens[0])
    bump_mtime(last.lidar_path)
    assert adapter.input_stamp(tokens[0]) == first_before


def test_semantickitti_stamp_follows_its_scan_and_sequence_files(kitti_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "dataset"
    shutil.copytree(kitti_root, root)
    adapter = kitti(root)
    first, second = adapter.scenes()[0].sample_tokens[:2]
    record = adapter.record(first)
    assert record.lidarseg_path is not None  # sequence 00 is labelled
    sequence = record.lidar_path.parent.parent
    for path in (*record_files(record), sequence / "poses.txt", sequence / "calib.txt", sequence / "times.txt"):
        check_stamp_follows_file(adapter, first, path)
    second_before = adapter.input_stamp(second)
    bump_mtime(record.lidar_path)
    assert adapter.input_stamp(second) == second_before  # scan 0's file is not scan 1's input


class Broken:
    """The adapter with one member replaced (everything else passes through)."""

    def __init__(self, adapter: Any, **members: Any) -> None:
        self._adapter = adapter
        self._members = members

    def __getattr__(self, name: str) -> Any:
        if name in self._members:
            return self._members[name]
        return getattr(self._adapter, name)


def _float64_scan(a: Any) -> Callable[..., LidarScan]:
    def scan(record: Any) -> LidarScan:
        s = a.scan(record)
        return LidarScan(xyz=s.xyz.astype(np.float64), intensity=s.intensity, ring=s.ring, label=s.label)
    return scan


def _label_overflow(a: Any) -> Callable[..., LidarScan]:
    def scan(record: Any) -> LidarScan:
        s = a.scan(record)
        label = s.label.copy()
        label[0] = len(a.class_names) + 1
        return LidarScan(xyz=s.xyz, intensity=s.intensity, ring=s.ring, label=label)
    return scan


def _raise_key_error(token: str) -> Any:
    raise KeyError(token)


def _counter() -> Callable[[str], Any]:
    calls = iter(range(1_000_000))
    return lambda token: {"call": next(calls)}


BREAKAGES: dict[str, tuple[Callable[[Any], dict[str, Any]], str]] = {
    "empty name": (lambda a: {"name": ""}, "adapter.name must be a non-empty str"),
    "class_names list": (lambda a: {"class_names": list(a.class_names)}, "class_names must be a non-empty tuple"),
    "scenes unsorted": (lambda a: {"scenes": lambda: tuple(reversed(a.scenes()))}, "must be sorted by name"),
    "token in two scenes": (lambda a: {"scenes": lambda: (*a.scenes(), SceneRecord("zz", a.scenes()[0].sample_tokens))},
                            "is in scenes"),
    "xyz float64": (lambda a: {"scan": _float64_scan(a)}, r"\.xyz must be"),
    "label past the classes": (lambda a: {"scan": _label_overflow(a)}, r"\.label reaches"),
    "unknown token KeyError": (lambda a: {"record": lambda t: a.record(t) if t != "no-such-sample-token-0000"
                                          else _raise_key_error(t)}, "must raise a DatasetError subclass"),
    "stamp not JSON": (lambda a: {"input_stamp": lambda t: {"path": Path(t)}}, "must be JSON-serialisable"),
    "stamp not deterministic": (lambda a: {"input_stamp": _counter()}, "differs between two calls"),
    "pose not rigid": (lambda a: {"record": lambda t: _scaled_pose(a, t)}, "rotation block is not orthonormal"),
}


def _scaled_pose(a: Any, token: str) -> Any:
    import dataclasses

    r = a.record(token)
    pose = r.global_from_lidar.copy()
    pose[:3, :3] *= 2.0
    return dataclasses.replace(r, global_from_lidar=pose)


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_check_adapter_catches_a_broken_member(kitti_root: Path, breakage: str) -> None:
    adapter = kitti(kitti_root)
    members, message = BREAKAGES[breakage]
    with pytest.raises(AssertionError, match=message):
        check_adapter(Broken(adapter, **members(adapter)), max_samples=1)


def test_stamp_check_catches_a_stamp_blind_to_mtimes(kitti_root: Path, tmp_path: Path) -> None:
    root = tmp_path / "dataset"
    shutil.copytree(kitti_root, root)
    adapter = kitti(root)
    token = adapter.scenes()[0].sample_tokens[0]
    blind = Broken(adapter, input_stamp=lambda t: {"token": t})
    with pytest.raises(AssertionError, match="did not change when"):
        check_stamp_follows_file(blind, token, adapter.record(token).lidar_path)


def test_a_dataroot_of_another_layout_is_named_as_such(tiny_world: TinyWorld, kitti_root: Path) -> None:
    """Opening SemanticKITTI on a nuScenes folder says what the folder looks like and which --dataset to pass."""
    from superflow.pipeline.base.errors import DatasetError
    from superflow.pipeline.datasets.catalog import ADAPTERS, layout_hint

    with pytest.raises(DatasetError, match=r"looks like another dataset instead: nuscenes .*pass --dataset nuscenes"):
        open_adapter(adapter_entry("semantickitti"), str(tiny_world.dataroot), tiny_world.version, adapters=ADAPTERS)
    with pytest.raises(DatasetError) as plain:  # without the list of known datasets: the adapter's own message
        open_adapter(adapter_entry("semantickitti"), str(tiny_world.dataroot), tiny_world.version)
    assert "looks like" not in str(plain.value)
    assert layout_hint(adapter_entry("semantickitti"), str(kitti_root), "", ADAPTERS) == ""
    assert layout_hint(adapter_entry("nuscenes"), str(kitti_root), "v1.0-trainval", ADAPTERS).startswith(
        f"{kitti_root} looks like another dataset instead: semantickitti")
