"""`superflow-pipeline inspect` on the folder `superflow-pipeline scans` writes: the summary's numbers are
the folder's, the sample block's class histogram is the reader's labels, and a shard-only message
(schema superflow.shard expected) never appears."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES
from superflow.pipeline.datasets.semantickitti.reader import SemanticKittiReader
from superflow.schemas import FRAMES, read_table
from superflow.synth.kitti import SyntheticKitti, write_synthetic_kitti


@pytest.fixture(scope="module")
def scans_out(tmp_path_factory: pytest.TempPathFactory) -> tuple[SyntheticKitti, Path]:
    kitti = write_synthetic_kitti(tmp_path_factory.mktemp("kitti"), sequences=("00", "08"), scans_per_sequence=2,
                                  azimuth_steps=90, beams=32)
    out = tmp_path_factory.mktemp("scans") / "out"
    result = CliRunner().invoke(pipeline_main, ["--log-level", "WARNING", "scans", "--dataset", "semantickitti",
                                                "--dataroot", str(kitti.root), "--out", str(out),
                                                "--max-scans-per-shard", "3"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return kitti, out


def _inspect(*args: str) -> str:
    result = CliRunner().invoke(pipeline_main, ["--log-level", "WARNING", "inspect", *args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def test_summary_of_a_scans_folder(scans_out: tuple[SyntheticKitti, Path]) -> None:
    _, out = scans_out
    rows = read_table(out / "frames.parquet", FRAMES).to_pylist()
    text = _inspect(str(out))
    assert "superflow.shard" not in text and "layout: scans" in text
    assert "samples: 4 ok, 0 quarantined (of 4)" in text
    assert f"scans groups: {len({r['shard'] for r in rows})}\nscenes: 2\ndataset: semantickitti" in text
    assert f"classes: {len(CLASS_NAMES)} ({', '.join(CLASS_NAMES)}; label 0 = ignore)" in text
    assert "poses: dataset" in text
    mean = float(re.search(r"per scan \(mean\): points ([0-9.]+)", text).group(1))
    assert mean == pytest.approx(np.mean([r["num_points"] for r in rows]), abs=0.05)
    assert re.search(r"on disk: scans [0-9.]+ MiB", text)


def test_sample_block_is_the_readers_labels(scans_out: tuple[SyntheticKitti, Path], tmp_path: Path) -> None:
    kitti, out = scans_out
    reader = SemanticKittiReader(kitti.root)
    scan = list(reader.scans("08"))[1]
    labels = reader.read_labels(scan.label_path, len(reader.read_scan(scan.velodyne_path)))
    text = _inspect(str(out), "--sample", scan.token, "--png", str(tmp_path / "png"))
    assert f"sample: {scan.token} (scans/scan-00001.zarr index 1)" in text
    assert f"neighbours: prev {scan.prev_token}, next -" in text
    counts = np.bincount(labels, minlength=len(CLASS_NAMES) + 1)
    top = [c for c in np.argsort(-counts[1:], kind="stable") + 1 if counts[c]][:5]
    assert "most frequent classes: " + ", ".join(f"{CLASS_NAMES[c - 1]} {counts[c]}" for c in top) in text
    labelled = int(counts[1:].sum())
    assert f"points {len(labels)}, labelled {labelled} ({100 * labelled / len(labels):.1f}%)" in text
    assert "png: not written (a scans folder" in text and not (tmp_path / "png").exists()
