"""Same seed -> byte-identical files; another seed -> another world; --skip-existing rebuilds only what is missing."""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.synth import SynthConfig, generate_world


def _micro(out: Path, seed: int = 5, skip: bool = False) -> SynthConfig:
    return SynthConfig(out=out, scenes=1, seed=seed, image_width=64, image_height=36, keyframes=2, azimuth_steps=90,
                       skip_existing=skip)


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_byte_identical_files(tmp_path: Path) -> None:
    generate_world(_micro(tmp_path / "a"))
    generate_world(_micro(tmp_path / "b"))
    a, b = _tree(tmp_path / "a"), _tree(tmp_path / "b")
    assert len(a) > 50 and a.keys() == b.keys()
    assert [name for name in a if a[name] != b[name]] == []
    generate_world(_micro(tmp_path / "c", seed=6))
    c = _tree(tmp_path / "c")
    points = [n for n in a if n.endswith(".pcd.bin")]
    assert all(n not in c for n in points)  # tokens and file names depend on the seed
    assert sorted(a[n] for n in points) != sorted(c[n] for n in c if n.endswith(".pcd.bin"))


def test_skip_existing_regenerates_only_missing_files_identically(tmp_path: Path) -> None:
    root = tmp_path / "w"
    generate_world(_micro(root))
    before = _tree(root)
    image = next(root.glob("samples/CAM_BACK/*.jpg"))
    sweep = next(root.glob("sweeps/LIDAR_TOP/*.pcd.bin"))
    image.unlink()
    sweep.write_bytes(b"")  # present but stale: skipping keeps it, which is the documented contract
    generate_world(_micro(root, skip=True))
    after = _tree(root)
    assert after[str(image.relative_to(root))] == before[str(image.relative_to(root))]
    assert after[str(sweep.relative_to(root))] == b""
    assert {n for n in before if before[n] != after[n]} == {str(sweep.relative_to(root))}
