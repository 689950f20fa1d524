"""The same toy graph gives byte-identical outputs on every scheduler: sync, threads, a local process
pool (whose workers run with one BLAS/OpenMP thread) and an existing dask distributed cluster."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from dag_toy_stages import DATASET, ENV_PROBE, STAGES, DoubleConfig, ToyConfig, TotalConfig, toy_graph, toy_units
from superflow.pipeline.dag import ArtifactStore, RunOptions, build_graph, run_pipeline
from superflow.pipeline.base.errors import StageError

UNITS = toy_units(n_scenes=2, per_scene=3, max_samples=2)


def run(out: Path, scheduler: str, graph: object = None, config: ToyConfig = ToyConfig(), strict: bool = False) -> None:
    summary = run_pipeline(
        graph or toy_graph(),  # type: ignore[arg-type]
        UNITS,
        config=config,
        out_dir=out,
        externals={"dataset": DATASET},
        options=RunOptions(scheduler=scheduler, workers=2, progress=False, strict=strict),
    )
    assert summary.ok


def data_files(out: Path, stages: tuple[str, ...] = ("double", "total", "report")) -> dict[str, bytes]:
    return {f"{p.parent.name}/{p.name}": p.read_bytes() for s in stages for p in sorted((out / "stages" / s).glob("*.npz"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("sync")
    run(out, "sync")
    return data_files(out)


def test_threads_match_sync(tmp_path: Path, reference: dict[str, bytes]) -> None:
    run(tmp_path, "threads")
    assert data_files(tmp_path) == reference and len(reference) == 12


@pytest.mark.slow
def test_process_pool_matches_sync_with_single_threaded_workers(tmp_path: Path, reference: dict[str, bytes]) -> None:
    graph = build_graph((*STAGES, ENV_PROBE), external_inputs=("dataset",))
    driver_env = os.environ.get("OMP_NUM_THREADS")
    run(tmp_path, "processes", graph)
    assert os.environ.get("OMP_NUM_THREADS") == driver_env  # only the workers were limited
    assert data_files(tmp_path) == reference
    store = ArtifactStore(tmp_path)
    envs = [store.read_outputs("envprobe", u.unit_id)["env"] for u in UNITS]
    assert {e["omp"] for e in envs} == {"1"}
    assert os.getpid() not in {e["pid"] for e in envs}
    assert len({e["pid"] for e in envs}) <= 2  # at most `workers` processes


@pytest.fixture(scope="module")
def cluster_address() -> Iterator[str]:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_distributed_cluster_matches_sync(tmp_path: Path, reference: dict[str, bytes], cluster_address: str) -> None:
    run(tmp_path, cluster_address)
    assert data_files(tmp_path) == reference


def test_distributed_cluster_reports_crashes_and_strict_stops(tmp_path: Path, cluster_address: str) -> None:
    with pytest.raises(StageError, match="'total' crashed"):
        run(tmp_path / "crash", cluster_address, config=ToyConfig(total=TotalConfig(crash=True)))
    with pytest.raises(StageError, match="strict run stopped"):
        run(tmp_path / "strict", cluster_address, config=ToyConfig(double=DoubleConfig(bad=("s1",))), strict=True)
