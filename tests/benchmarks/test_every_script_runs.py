"""Every script in benchmarks/ runs to the end at its smallest size (the figures are not checked: a
benchmark asserts nothing). A script that cannot run here is in SKIPPED with the reason, and a file in
benchmarks/ that is in neither table fails the inventory test, so nothing is left out unnoticed.

The runs take ~15 minutes in all on the loaded 2-core machine (a minute or more each for the scripts
that generate a world or pretrain), too long for every CI run: they run when SUPERFLOW_BENCH_TESTS=1
(`SUPERFLOW_BENCH_TESTS=1 .venv/bin/python -m pytest tests/benchmarks -q`) and are reported as skipped,
with that reason, otherwise. The inventory and library tests always run (they are quick)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BENCHMARKS = REPO / "benchmarks"

# script: arguments at its smallest size ("{tmp}" is a fresh folder, "{scans}" a tiny scans output).
SMALLEST: dict[str, tuple[str, ...]] = {
    "bench_chunk_checksum.py": ("--samples", "2", "--points", "500", "--repeats", "1"),
    "bench_corruptions.py": ("--repeats", "1", "--cache", "{tmp}/cache"),
    "bench_feature_clusters.py": ("--keyframes", "1", "--image-size", "160x96", "--k", "4", "--sample-images", "2",
                                  "--world", "{tmp}/world"),
    "bench_memory.py": ("--samples", "1", "--unit-sizes", "1", "--image-size", "160x96", "--world", "{tmp}/world"),
    "bench_pipeline.py": ("--samples", "1", "--image-size", "160x96", "--repeats", "1", "--cores", "2",
                          "--world", "{tmp}/world"),
    "bench_pooling.py": ("--repeats", "1", "--width", "160", "--height", "96"),
    "bench_shard_io.py": ("--samples", "3", "--points", "50", "--repeats", "1"),
    "bench_sparse_conv.py": ("--voxels", "300", "--channels", "4", "--repeats", "1", "--azimuths", "256",
                             "--no-spconv"),
    "bench_startup.py": ("--samples", "1", "--repeats", "1", "--schedulers", "sync", "--world", "{tmp}/world"),
    "bench_superpixels.py": ("--images", "1", "--height", "96", "--width", "160"),
    "bench_disk.py": ("--world", "{tmp}/world", "--scenes", "1", "--keyframes", "2", "--unit-samples", "1",
                      "--workers", "1", "--modes", "keep-raw,release"),
    "bench_train_step.py": ("step", "--backbone", "minkunet18", "--width-scale", "0.125", "--batch", "1", "--steps",
                            "1", "--warmup", "0", "--workers", "0", "--points", "2000", "--samples", "2"),
    "bench_waymo.py": ("--frames", "2", "--top", "8x64", "--image-width", "48", "--projection", "--out", "{tmp}/waymo"),
    "compare_normalize.py": ("--workdir", "{tmp}/work", "--keyframes", "2", "--pretrain-epochs", "1",
                             "--probe-epochs", "1", "--seeds", "0", "--modes", "point_mean"),
    "compare_outputs.py": ("{scans}", "{scans}"),
    "compare_superpixels_lp.py": ("--workdir", "{tmp}/work", "--keyframes", "2", "--image-size", "160x96",
                                  "--azimuth-steps", "64", "--pretrain-epochs", "1", "--probe-epochs", "1",
                                  "--workers", "1", "--backends", "synthetic_gt"),
    "device_env.py": ("{tmp}/env.json",),
    "faults.py": ("--faults", "4", "--per-round", "2", "--kills", "0", "--shard-trials", "1", "--scenes", "1",
                  "--keyframes", "2", "--kinds", "points_nan,image_fifo,deleted_work_entry,foreign_folder",
                  "--workdir", "{tmp}/work"),
    "view_consistency_stats.py": ("--workdir", "{tmp}/work", "--scenes", "1", "--keyframes", "2",
                                  "--azimuth-steps", "64"),
}

# file: why this test does not run it (each is still run somewhere, or cannot be here).
SKIPPED: dict[str, str] = {
    "device_check.sh": "run by tests/benchmarks/test_device_check.py (--cpu-dry-run, every phase)",
    "device_summary.py": "run by device_check.sh, so by tests/benchmarks/test_device_check.py",
    "device_wheels.sh": "downloads wheels from PyPI (no network in tests)",
    "fault_kinds.py": "a library of faults.py (no main): imported by test_libraries_import and run through faults.py",
    "fault_models.py": "a library of faults.py (no main): imported by test_libraries_import and run through faults.py",
    "fault_runs.py": "a library of faults.py (no main): imported by test_libraries_import and run through faults.py",
    "fault_scenarios.py": "a library of faults.py (no main): imported by test_libraries_import and run through faults.py",
    "trained_tests_matrix.py": "runs the suite's trained-figure tests under 3 kernels x 2 thread counts (~30 CPU-min); "
                               "the tests themselves run in the suite",
    "photo_world.py": "a library of bench_pipeline.py --source photos (no main): imported by test_libraries_import",
}
LIBRARIES = ("fault_kinds.py", "fault_models.py", "fault_runs.py", "fault_scenarios.py", "photo_world.py")


def test_every_script_is_run_or_skipped_with_a_reason() -> None:
    files = {p.name for p in BENCHMARKS.iterdir() if p.suffix in (".py", ".sh")}
    assert files == set(SMALLEST) | set(SKIPPED), "add the new script to SMALLEST (or SKIPPED, with why)"
    assert not set(SMALLEST) & set(SKIPPED)


@pytest.mark.parametrize("name", LIBRARIES)
def test_libraries_import(name: str) -> None:
    spec = importlib.util.spec_from_file_location(f"bench_{name[:-3]}", BENCHMARKS / name)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
        del sys.modules[spec.name]
    assert [n for n in vars(module) if not n.startswith("_")], f"{name} defines nothing"


@pytest.fixture(scope="module")
def scans(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from click.testing import CliRunner

    from superflow.cli import pipeline_main
    from superflow.synth.kitti import write_synthetic_kitti

    kitti = write_synthetic_kitti(tmp_path_factory.mktemp("kitti"), sequences=("00",), scans_per_sequence=1,
                                  azimuth_steps=64, beams=32)
    out = tmp_path_factory.mktemp("scans") / "out"
    result = CliRunner().invoke(pipeline_main, ["--log-level", "WARNING", "scans", "--dataset", "semantickitti",
                                                "--dataroot", str(kitti.root), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


BENCH_TESTS = os.environ.get("SUPERFLOW_BENCH_TESTS") == "1"


@pytest.mark.slow
@pytest.mark.skipif(not BENCH_TESTS, reason="runs every benchmark script (~15 min): set SUPERFLOW_BENCH_TESTS=1")
@pytest.mark.parametrize("name", sorted(SMALLEST))
def test_script_runs_at_its_smallest_size(name: str, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    fill = {"tmp": str(tmp_path)}
    if any("{scans}" in a for a in SMALLEST[name]):
        fill["scans"] = str(request.getfixturevalue("scans"))
    args = [a.format(**fill) for a in SMALLEST[name]]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(BENCHMARKS / name), *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, f"{name} {' '.join(args)}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    assert (done.stdout + done.stderr).strip(), f"{name} printed nothing"
