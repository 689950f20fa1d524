"""What the tests of the folder-of-scans datasets (RELLIS-3D, SynLiDAR, DAPS-3D, Synth4D) share: a run
through the engine from the command line, the stored scans read back, an independent learning map, and
the two bad inputs every dataset must survive (a wrong layout, a truncated point file in a run)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.datasets.catalog import ADAPTERS, PIPELINE_DEFAULT_VERSION, adapter_entry, open_adapter
from superflow.schemas import FRAMES, STATUS_OK, open_group, read_table
from superflow.schemas.scans import SCANS

DATASETS_DIR = Path(__file__).resolve().parents[3] / "pipeline" / "datasets"


def open_dataset(name: str, root: Path, *, version: str = PIPELINE_DEFAULT_VERSION, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> Any:
    """The catalog's adapter `name` over `root`, as a run opens it (with the other datasets for the hint;
    `version` as a run without --version has it)."""
    return open_adapter(adapter_entry(name), str(root), version, split=split, scenes=scenes, label_config=label_config,
                        adapters=ADAPTERS)


def yaml_map(dataset: str, config: str) -> dict[int, int]:
    """The packaged label config's learning_map, read with plain yaml (not the code under test)."""
    return yaml.safe_load((DATASETS_DIR / dataset / f"{config}.yaml").read_text())["learning_map"]


def mapped(raw: np.ndarray, learning_map: dict[int, int]) -> np.ndarray:
    """(N,) uint8: each raw id through the map, one dict lookup a point."""
    return np.array([learning_map[int(r)] for r in raw], dtype=np.uint8)


def run_cli(dataset: str, root: Path, out: Path, *args: str) -> tuple[int, str]:
    """`superflow-pipeline run --dataset D --dataroot R --out O ARGS` in process: (exit code, output)."""
    result = CliRunner().invoke(pipeline_main, ["run", "--dataset", dataset, "--dataroot", str(root), "--out", str(out),
                                                "--scheduler", "sync", "--no-progress", *args])
    return result.exit_code, result.output


def frames(out: Path) -> list[dict]:
    return read_table(out / "frames.parquet", FRAMES).to_pylist()


def stored(out: Path, row: dict) -> dict[str, Any]:
    """The arrays one frame row's scan was written with, and its group's attributes."""
    group = open_group(out / row["shard"], SCANS)
    i = row["index_in_shard"]
    lo, hi = group["points/offsets"][i:i + 2]
    arrays: dict[str, Any] = {name: group[f"points/{name}"][lo:hi] for name in ("xyz", "intensity", "ring", "label")}
    arrays["global_from_lidar"] = group["calib/global_from_lidar"][i]
    arrays["attrs"] = dict(group.attrs)
    return arrays


def check_engine_run(dataset: str, root: Path, out: Path, *args: str) -> list[dict]:
    """Run the dataset through the engine; every scan `ok` and stored exactly as the adapter reads it."""
    code, output = run_cli(dataset, root, out, *args)
    assert code == 0, output
    adapter = open_dataset(dataset, root, **_options(args))
    rows = frames(out)
    assert [r["sample_token"] for r in rows] == [t for s in adapter.scenes() for t in s.sample_tokens]
    for row in rows:
        assert row["status"] == STATUS_OK, row["status"]
        scan = adapter.scan(adapter.record(row["sample_token"]))
        got = stored(out, row)
        assert row["num_points"] == len(scan) and row["dataset"] == adapter.name
        for name in ("xyz", "intensity", "ring", "label"):
            np.testing.assert_array_equal(got[name], getattr(scan, name))
        assert got["attrs"]["class_names"] == list(adapter.class_names)
    return rows


def _options(args: tuple[str, ...]) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for key, value in (a.split("=", 1) for a in args if a.startswith("dataset.")):
        options[key.removeprefix("dataset.")] = value
    if "--version" in args:
        options["version"] = args[args.index("--version") + 1]
    return options


def check_truncated_scan_is_quarantined(dataset: str, root: Path, out: Path, token: str, *args: str) -> None:
    """A points file cut to a size that is no whole record: that scan alone is quarantined, naming it."""
    adapter = open_dataset(dataset, root, **_options(args))
    path = adapter.record(token).lidar_path
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2 + 3])
    with pytest.raises(DatasetError, match=path.name):
        adapter.scan(adapter.record(token))
    code, output = run_cli(dataset, root, out, *args)
    assert code == 1, output  # the run ends, telling what was quarantined
    rows = {r["sample_token"]: r for r in frames(out)}
    assert rows[token]["status"].startswith("quarantined:points:") and path.name in rows[token]["status"]
    assert all(r["status"] == STATUS_OK for t, r in rows.items() if t != token)


def check_wrong_layout(dataset: str, other_root: Path, expected_folder: str, looks_like: str) -> None:
    """Opening `dataset` on another dataset's folder names the folder it expected and what the folder is."""
    with pytest.raises(DatasetError) as info:
        open_dataset(dataset, other_root)
    message = str(info.value)
    assert expected_folder in message, message
    assert f"looks like another dataset instead: {looks_like}" in message and f"--dataset {looks_like}" in message
