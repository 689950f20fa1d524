"""docs/ADDING_A_DATASET.md's example adapter and catalog entry, run as written: the block after
`<!-- example-adapter -->` is exec'd into the module `superflow.pipeline.datasets.toy.adapter` (the
path the doc gives it), checked on a toy dataset written here, and run through the engine with the
block after `<!-- example-entry -->` (exec'd in the catalog's namespace, as the doc says it is written).

Known answers: the toy dataset's points, labels and poses are written here, so the adapter's scans
and records must give them back exactly; scene "b" frame 1 has no labels file, so its labels are all 0.
The engine run goes through `run_preprocess` with `output.layout=scans` and `adapters=(*ADAPTERS, TOY)`.
"""

from __future__ import annotations

import re
import sys
import types
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import superflow.pipeline.datasets.catalog as catalog
from superflow.pipeline.dag import RunOptions
from superflow.pipeline.base.errors import CalibrationError, DataFileError, MissingRecordError, MissingTableError
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.run.scans import scans_config
from superflow.schemas import FRAMES, QUARANTINED_PREFIX, STATUS_OK, open_group, read_table
from superflow.schemas.errors import ConfigError
from superflow.schemas.scans import SCANS
from tests.pipeline.datasets.adapter_contract import check_adapter, check_stamp_follows_file, record_files

DOC = Path(__file__).resolve().parents[3] / "docs" / "ADDING_A_DATASET.md"
MARKER = "<!-- example-adapter -->"
ENTRY_MARKER = "<!-- example-entry -->"
MODULE = "superflow.pipeline.datasets.toy.adapter"
FRAMES_PER_SCENE = {"a": 3, "b": 2}
T0_US = 1_600_000_000_000_000


def example_source(marker: str = MARKER) -> str:
    """The python block right after `marker`."""
    text = DOC.read_text()
    assert text.count(marker) == 1, f"{DOC} must hold exactly one {marker}"
    match = re.match(r"\s*```python\n(.*?)\n```", text.split(marker, 1)[1], re.DOTALL)
    assert match, f"{DOC}: a ```python block must follow {marker}"
    return match.group(1)


@pytest.fixture(scope="module")
def toy() -> Iterator[types.ModuleType]:
    """The doc's adapter module, importable under the path the doc gives it (its entry imports it)."""
    module = types.ModuleType(MODULE)
    exec(compile(example_source(), str(DOC), "exec"), module.__dict__)  # noqa: S102 - our own doc
    package = types.ModuleType(MODULE.rsplit(".", 1)[0])
    package.adapter = module  # type: ignore[attr-defined]
    saved = {name: sys.modules.get(name) for name in (package.__name__, MODULE)}
    sys.modules.update({package.__name__: package, MODULE: module})
    yield module
    for name, old in saved.items():
        if old is None:
            sys.modules.pop(name, None)
        else:
            sys.modules[name] = old


@pytest.fixture(scope="module")
def toy_entry(toy: types.ModuleType) -> catalog.AdapterEntry:
    """The doc's catalog entry, exec'd where the doc says it is written (the catalog's namespace)."""
    namespace = dict(vars(catalog))
    exec(compile(example_source(ENTRY_MARKER), str(DOC), "exec"), namespace)  # noqa: S102 - our own doc
    return namespace["TOY"]


def _pose(scene: str, i: int) -> np.ndarray:
    yaw = 0.3 * i + (1.0 if scene == "b" else 0.0)
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    pose[:3, 3] = [100.0 + 2.5 * i, -40.0, 1.8]
    return pose


def write_toy(root: Path) -> dict[str, dict[str, Any]]:
    """Write the toy dataset; returns token -> {points, labels (None: no file), pose, timestamp_us}."""
    rng = np.random.default_rng(3)
    truth: dict[str, dict[str, Any]] = {}
    for scene, count in FRAMES_PER_SCENE.items():
        folder = root / scene
        folder.mkdir(parents=True)
        lines = []
        for i in range(count):
            n = 40 + 7 * i
            points = rng.uniform(-20, 20, size=(n, 4)).astype(np.float32)
            np.save(folder / f"{i:06d}.npy", points)
            labels = None
            if not (scene == "b" and i == 1):
                labels = rng.integers(0, 4, size=n).astype(np.uint8)
                np.save(folder / f"{i:06d}.labels.npy", labels)
            t_us = T0_US + i * 100_000
            lines.append(f"{t_us} " + " ".join(f"{v:.17g}" for v in _pose(scene, i)[:3].ravel()))
            truth[f"{scene}/{i:06d}"] = {"points": points, "labels": labels, "pose": _pose(scene, i), "timestamp_us": t_us}
        (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    return truth


@pytest.fixture()
def toy_root(tmp_path: Path) -> tuple[Path, dict[str, dict[str, Any]]]:
    root = tmp_path / "toy"
    return root, write_toy(root)


def test_example_adapter_meets_the_contract(toy: types.ModuleType, toy_root: tuple[Path, dict]) -> None:
    root, truth = toy_root
    adapter = toy.ToyAdapter(root)
    check_adapter(adapter)
    assert [(s.name, s.sample_tokens) for s in adapter.scenes()] == [
        ("a", ("a/000000", "a/000001", "a/000002")), ("b", ("b/000000", "b/000001"))]
    for token, want in truth.items():
        record = adapter.record(token)
        scan = adapter.scan(record)
        np.testing.assert_array_equal(scan.xyz, want["points"][:, :3])
        np.testing.assert_array_equal(scan.intensity, want["points"][:, 3])
        np.testing.assert_array_equal(scan.label, want["labels"] if want["labels"] is not None else 0)
        assert (record.lidarseg_path is None) == (want["labels"] is None)
        np.testing.assert_allclose(record.global_from_lidar, want["pose"], rtol=0, atol=1e-12)
        assert record.timestamp_us == want["timestamp_us"]
    assert [s.sample_tokens for s in toy.ToyAdapter(root, scenes=("b",)).scenes()] == [("b/000000", "b/000001")]


def test_example_stamp_follows_its_files(toy: types.ModuleType, toy_root: tuple[Path, dict]) -> None:
    root, _ = toy_root
    adapter = toy.ToyAdapter(root)
    for token in ("a/000001", "b/000001"):
        for path in (*record_files(adapter.record(token)), root / token.split("/")[0] / "poses.txt"):
            check_stamp_follows_file(adapter, token, path)
    # The missing labels file of b/000001 is in its stamp: writing it changes the stamp.
    before = adapter.input_stamp("b/000001")
    np.save(root / "b" / "000001.labels.npy", np.ones(47, np.uint8))
    assert adapter.input_stamp("b/000001") != before


def test_example_raises_the_dataset_errors_the_doc_lists(toy: types.ModuleType, toy_root: tuple[Path, dict]) -> None:
    root, _ = toy_root
    adapter = toy.ToyAdapter(root)
    with pytest.raises(MissingRecordError, match="a/000009"):
        adapter.record("a/000009")
    (root / "a" / "000001.npy").write_bytes(b"\x93NUMPY trunc")
    with pytest.raises(DataFileError, match="000001.npy"):
        adapter.scan(adapter.record("a/000001"))
    (root / "a" / "000002.npy").unlink()
    with pytest.raises(DataFileError, match="000002.npy"):
        adapter.scan(adapter.record("a/000002"))
    np.save(root / "a" / "000000.labels.npy", np.zeros(3, np.uint8))
    with pytest.raises(DataFileError, match="3 labels for 40 points"):
        adapter.scan(adapter.record("a/000000"))
    poses = root / "b" / "poses.txt"
    lines = poses.read_text().splitlines()
    lines[1] = lines[1].split()[0] + " " + " ".join(["2", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"])
    poses.write_text("\n".join(lines) + "\n")
    adapter = toy.ToyAdapter(root)
    with pytest.raises(CalibrationError, match=r"poses.txt line 2"):
        adapter.record("b/000001")
    poses.write_text("1 2 3\n")
    with pytest.raises(MissingTableError, match="13 numbers"):
        toy.ToyAdapter(root)


def test_example_runs_through_the_engine(toy_entry: catalog.AdapterEntry, toy: types.ModuleType,
                                         toy_root: tuple[Path, dict], tmp_path: Path) -> None:
    root, truth = toy_root
    assert toy_entry.name == "toy" and toy_entry.index_files == ("*/poses.txt",)
    with pytest.raises(ConfigError, match="the toy format has no splits"):
        catalog.open_adapter(toy_entry, str(root), "", split="train")
    adapters = (*catalog.ADAPTERS, toy_entry)
    (root / "b" / "000000.npy").write_bytes(b"not a npy file")  # one bad sample: quarantined, not fatal
    out = tmp_path / "out"
    result = run_preprocess(scans_config("toy", root), out, RunOptions(scheduler="sync", progress=False), adapters=adapters)
    assert result.frames_written
    rows = {r["sample_token"]: r for r in read_table(out / "frames.parquet", FRAMES).to_pylist()}
    assert list(rows) == list(truth)
    bad = rows.pop("b/000000")
    assert bad["status"].startswith(QUARANTINED_PREFIX) and "b/000000.npy is missing or not a .npy" in bad["status"]
    for token, row in rows.items():
        assert (row["status"], row["dataset"], row["scene_name"]) == (STATUS_OK, "toy", token[0])
        assert row["num_points"] == len(truth[token]["points"]) and row["timestamp_us"] == truth[token]["timestamp_us"]
        group = open_group(out / row["shard"], SCANS)
        assert group.attrs["class_names"] == list(toy.CLASS_NAMES)
        i = row["index_in_shard"]
        lo, hi = group["points/offsets"][i:i + 2]
        np.testing.assert_array_equal(group["points/xyz"][lo:hi], truth[token]["points"][:, :3])
        np.testing.assert_array_equal(group["calib/global_from_lidar"][i], truth[token]["pose"])
