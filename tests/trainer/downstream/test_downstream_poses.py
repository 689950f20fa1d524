"""Temporal voting where poses exist, a clear "cannot vote" where they do not, and the re-run advice for a
scans folder written before the scans layout recorded its poses (superflow.scans v2)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.scans import write_scans
from superflow.schemas.errors import SchemaVersionError
from superflow.synth.kitti import write_synthetic_kitti
from superflow.trainer.cli import main
from superflow.trainer.downstream.evaluate import evaluate_model
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import train_downstream
from tests.pipeline.run.poseless_adapter import POSELESS, WITH_POSELESS
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY, tiny_config, write_scans_folder


@pytest.fixture(scope="module")
def poseless(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny static world written as a dataset without poses (attr poses = none, identity stored)."""
    return write_scans_folder(tmp_path_factory.mktemp("poseless"), poses="none", dataset="semanticstf")


@pytest.fixture(scope="module")
def probe(tmp_path_factory: pytest.TempPathFactory, poseless: Path) -> Path:
    run = tmp_path_factory.mktemp("probe") / "lp"
    config = tiny_config("optim.epochs=2", "run.cache_features=true", *NO_AUGMENT)
    train_downstream(config, poseless, run, mode="linear_probe", init="random", split_file=run.parent / "splits.json")
    return run


def test_without_poses_evaluate_says_why_it_cannot_vote(poseless: Path, probe: Path) -> None:
    index = load_scan_index(poseless)
    assert index.poses == "none" and not index.has_poses
    result = CliRunner().invoke(main, ["evaluate", "--data", str(poseless), "--model", str(probe), "--device", "cpu",
                                       "--sweep", "0.1,1.0"])
    assert result.exit_code == 0, result.output
    assert "temporal voting: cannot vote: semanticstf has no poses" in result.output
    assert "records poses = 'none'" in result.output and "with temporal voting (sigma" not in result.output
    doc = json.loads((probe / "eval.json").read_text())
    assert doc["with_voting"] is None and doc["sigma"] is None and doc["sigma_sweep"] == []
    assert "semanticstf has no poses" in doc["voting_unavailable"]
    assert doc["without_voting"]["miou"] is not None and doc["dataset"] == "semanticstf"
    # --no-voting asks for nothing it cannot do: nothing to explain.
    quiet = evaluate_model(probe, poseless, voting=False, device="cpu", write=False)
    assert quiet.voting_unavailable is None and quiet.miou == pytest.approx(doc["without_voting"]["miou"])


def test_with_poses_the_same_scans_vote(scans_master: Path, tmp_path: Path) -> None:
    run = tmp_path / "lp"
    config = tiny_config("optim.epochs=2", "run.cache_features=true", *NO_AUGMENT)
    train_downstream(config, scans_master, run, mode="linear_probe", init="random", split_file=tmp_path / "splits.json")
    result = evaluate_model(run, scans_master, device="cpu")
    assert load_scan_index(scans_master).has_poses
    assert result.voting_unavailable is None and result.voted_miou is not None
    assert result.mean_votes == pytest.approx(7 / 3)  # every point finds its t-1 and t+1 twin (helpers.py)
    assert json.loads((run / "eval.json").read_text())["voting_unavailable"] is None


@pytest.fixture(scope="module")
def kitti(tmp_path_factory: pytest.TempPathFactory):
    return write_synthetic_kitti(tmp_path_factory.mktemp("kitti"), sequences=("00", "08"), scans_per_sequence=3,
                                 azimuth_steps=90, beams=32)


def test_a_pipeline_folder_without_poses_is_evaluated_without_voting(kitti, tmp_path: Path) -> None:
    out = write_scans(POSELESS.name, kitti.root, tmp_path / "scans", options=RunOptions(scheduler="sync", progress=False),
                      adapters=WITH_POSELESS).out
    run = tmp_path / "lp"
    result = CliRunner().invoke(main, ["linear-probe", "--data", str(out), "--out", str(run), "--init", "random", *TINY,
                                       "optim.epochs=1", "data.val_scenes=[08]", *NO_AUGMENT])
    assert result.exit_code == 0, result.output
    result = CliRunner().invoke(main, ["evaluate", "--data", str(out), "--model", str(run), "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert f"cannot vote: {POSELESS.name} has no poses" in result.output
    assert json.loads((run / "eval.json").read_text())["with_voting"] is None


def _downgrade(out: Path) -> None:
    """Make every scans group look as the write stage wrote it before attr poses: version 2, no poses."""
    for meta_path in sorted((out / "scans").glob("*.zarr/zarr.json")):
        meta = json.loads(meta_path.read_text())
        meta["attributes"]["schema_version"] = 2
        del meta["attributes"]["poses"]
        meta_path.write_text(json.dumps(meta))


def test_a_version_2_folder_is_refused_with_advice_that_works(kitti, tmp_path: Path) -> None:
    out = write_scans("semantickitti", kitti.root, tmp_path / "scans").out
    _downgrade(out)
    with pytest.raises(SchemaVersionError) as caught:
        load_scan_index(out)
    message = str(caught.value)
    assert ("found schema superflow.scans v2, this code expects superflow.scans v3; re-run the 'write' stage: "
            "superflow-pipeline run --stage write --force; for this folder: superflow-pipeline run") in message
    command = shlex.split(message.split("for this folder: ", 1)[1])
    assert command[0] == "superflow-pipeline" and command[command.index("--out") + 1] == str(out)
    rerun = CliRunner().invoke(pipeline_main, [*command[1:], "--no-progress"])
    assert rerun.exit_code == 0, rerun.output
    index = load_scan_index(out)
    assert index.poses == "dataset" and len(index.scans) == 6
    assert ScanReader(index).read(index.scans[-1].token).xyz.shape[1] == 3
