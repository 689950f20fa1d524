"""Same seed -> byte-identical files; another seed -> another world; --skip-existing rebuilds only what is missing."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from superflow.synth.config import SynthConfig
from superflow.synth.generate import generate_world
from superflow.synth.world import build_scene_world
from superflow.schemas.errors import ConfigError


def _micro(out: Path, skip: bool = False) -> SynthConfig:
    return SynthConfig(out=out, scenes=1, seed=5, image_width=64, image_height=36, keyframes=2, azimuth_steps=90,
                       skip_existing=skip)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def micro_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("micro") / "a"
    generate_world(_micro(root))
    return root


def test_same_seed_gives_byte_identical_files(micro_world: Path, tmp_path: Path) -> None:
    generate_world(_micro(tmp_path / "b"))
    a, b = _tree(micro_world), _tree(tmp_path / "b")
    assert len(a) > 50 and a.keys() == b.keys()
    assert [name for name in a if a[name] != b[name]] == []


def test_another_seed_gives_another_world() -> None:
    first, second = build_scene_world(5, 0, 2.0), build_scene_world(6, 0, 2.0)
    assert not np.array_equal(first.curve.xy, second.curve.xy)
    assert [o.raw_class for o in first.objects] != [o.raw_class for o in second.objects]
    # ... but each scene of one seed is reproducible on its own.
    again = build_scene_world(5, 0, 2.0)
    assert [o.size_lwh for o in again.objects] == [o.size_lwh for o in first.objects]


def test_skip_existing_regenerates_only_missing_files_identically(micro_world: Path, tmp_path: Path) -> None:
    root = tmp_path / "w"
    shutil.copytree(micro_world, root)
    before = _tree(root)
    image = next(root.glob("samples/CAM_BACK/*.jpg"))
    sweep = next(root.glob("sweeps/LIDAR_TOP/*.pcd.bin"))
    image.unlink()
    sweep.write_bytes(b"")  # present but stale: skipping keeps it, which is the documented contract
    generate_world(_micro(root, skip=True))
    after = _tree(root)
    assert after[str(image.relative_to(root))] == before[str(image.relative_to(root))]
    assert {n for n in before if before[n] != after[n]} == {str(sweep.relative_to(root))}


def test_refuses_to_mix_worlds_or_overwrite_foreign_datasets(micro_world: Path, tmp_path: Path) -> None:
    root = tmp_path / "w"
    shutil.copytree(micro_world, root)
    other = SynthConfig(out=root, scenes=1, seed=6, image_width=64, image_height=36, keyframes=2, azimuth_steps=90)
    with pytest.raises(ConfigError, match="other settings"):
        generate_world(other)
    foreign = tmp_path / "real"
    (foreign / "v1.0-trainval").mkdir(parents=True)
    (foreign / "v1.0-trainval" / "scene.json").write_text("[]")
    with pytest.raises(ConfigError, match="did not write"):
        generate_world(_micro(foreign))
