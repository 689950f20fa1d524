"""Data portions end to end: the stride lists written once beside the data and reused, finetune with each
portion name, a run's portion.txt passed back, a user's list accepted, bad lists refused, and nuScenes
(the tiny synthetic world) keeping Table 2's scene-nested splits."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from superflow.pipeline.run.scans import write_scans
from superflow.synth.kitti import write_synthetic_kitti
from superflow.trainer.cli import main
from superflow.trainer.downstream.scans import load_scan_index
from superflow.trainer.downstream.selection import select_scans
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.portions import read_portion_file
from superflow.trainer.eval.splits import read_splits
from tests.trainer.downstream.helpers import NO_AUGMENT, TINY

STEP = (*TINY, *NO_AUGMENT, "optim.epochs=2", "run.max_steps=1", "data.val_scenes=[08]")


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def kitti_scans(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Synthetic SemanticKITTI: 00 and 01 train (5 scans each), 08 validates (2 scans), as a scans folder."""
    root = tmp_path_factory.mktemp("kitti")
    kitti = write_synthetic_kitti(root / "raw", sequences=("00", "01", "08"), scans_per_sequence=5, azimuth_steps=90,
                                  beams=32)
    return write_scans("semantickitti", kitti.root, root / "scans").out


def _expected(k: int) -> list[str]:
    """The stride rule by hand: 00's then 01's tokens (scene, then time = frame number), every k-th from the first."""
    return [f"{seq}_{i:06d}" for seq in ("00", "01") for i in range(5)][::k]


def test_finetune_takes_every_portion_name(kitti_scans: Path, tmp_path: Path) -> None:
    out = _invoke("portions", "--data", str(kitti_scans), "--val-scenes", "08")
    assert "semantickitti: 10 training scans, validation 08 (5 scans); rule stride" in out
    lists = kitti_scans / "portions"
    assert sorted(p.name for p in lists.iterdir()) == ["10pct.txt", "1pct.txt", "full.txt", "half.txt"]
    for spelling, stem, k, label in (("1%", "1pct", 100, "1%"), ("10%", "10pct", 10, "10%"), ("half", "half", 2, "Half"),
                                     ("Full", "full", 1, "Full")):
        stored = read_portion_file(lists / f"{stem}.txt")
        assert list(stored.tokens) == _expected(k) and stored.header["portion"] == label
        assert stored.header["rule"].startswith(f"stride {k}: ")
        run = tmp_path / f"ft-{stem}"
        flag = "--portion" if k in (10, 1) else "--fraction"
        out = _invoke("finetune", "--data", str(kitti_scans), "--out", str(run), "--init", "random", flag, spelling, *STEP)
        assert f"on {len(_expected(k))} scans" in out
        assert list(read_portion_file(run / "portion.txt").tokens) == _expected(k)
        data = torch.load(run / "model.pt", weights_only=True)["data"]
        assert (data["portion"], data["portion_rule"], data["split_file"]) == (label, "stride", str(lists / f"{stem}.txt"))
    # The lists were written once: the runs reused them.
    assert read_portion_file(lists / "half.txt").tokens == tuple(_expected(2))


def test_a_run_portion_and_a_user_list_are_taken_back(kitti_scans: Path, tmp_path: Path) -> None:
    first = tmp_path / "first"
    _invoke("finetune", "--data", str(kitti_scans), "--out", str(first), "--init", "random", "--fraction", "half", *STEP)
    again = tmp_path / "again"
    out = _invoke("finetune", "--data", str(kitti_scans), "--out", str(again), "--init", "random",
                  "--portion-file", str(first / "portion.txt"), *STEP)  # its header names the portion: Half
    assert "on 5 scans" in out
    assert read_portion_file(again / "portion.txt").tokens == read_portion_file(first / "portion.txt").tokens
    data = torch.load(again / "model.pt", weights_only=True)["data"]
    assert (data["portion"], data["portion_rule"], data["split_file"]) == ("Half", "file", str(first / "portion.txt"))
    # A published list has no header: the user says which portion it is.
    published = tmp_path / "published_1pct.txt"
    published.write_text("01_000003\n00_000004\n")
    mine = tmp_path / "mine"
    result = CliRunner().invoke(main, ["finetune", "--data", str(kitti_scans), "--out", str(mine), "--init", "random",
                                       "--portion-file", str(published), *STEP])
    assert result.exit_code != 0 and "names no portion" in result.output and "--fraction 1%" in result.output
    _invoke("finetune", "--data", str(kitti_scans), "--out", str(mine), "--init", "random", "--portion-file",
            str(published), "--fraction", "1%", *STEP)
    assert read_portion_file(mine / "portion.txt").tokens == ("00_000004", "01_000003")  # the run's, in time order
    assert torch.load(mine / "model.pt", weights_only=True)["data"]["portion"] == "1%"


def test_bad_lists_are_refused_naming_the_file_and_the_tokens(kitti_scans: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.txt"
    cases = (
        ("# portion: 1%\n00_000001\n00_000777\nscene-0001\n", "2 of 3 token(s) are not training scans of this folder: "
                                                              "00_000777, scene-0001"),
        ("# portion: 1%\n00_000001\n08_000000\n", "1 token(s) are validation scans, which training must not see: 08_000000"),
        ("# portion: 10%\n00_000001\n", "is the 10% portion (its header), but this run asks for 1%"),
    )
    for text, message in cases:
        bad.write_text(text)
        result = CliRunner().invoke(main, ["finetune", "--data", str(kitti_scans), "--out", str(tmp_path / "run"),
                                           "--init", "random", "--portion-file", str(bad), "--fraction", "1%", *STEP])
        assert result.exit_code != 0, text
        assert str(bad) in result.output and message in " ".join(result.output.split()), result.output
        assert not (tmp_path / "run" / "model.pt").exists()
    result = CliRunner().invoke(main, ["finetune", "--data", str(kitti_scans), "--out", str(tmp_path / "run"),
                                       "--init", "random", "--fraction", "0.3", *STEP])
    assert result.exit_code != 0 and "fraction 0.3 is not 1/k" in result.output


def test_stride_lists_of_another_training_set_are_refused(kitti_scans: Path, tmp_path: Path) -> None:
    index = load_scan_index(kitti_scans)
    split = tmp_path / "label_splits.json"
    first = select_scans(index, val_scenes=["08"], fraction=0.5, split_file=split)
    stamp = (tmp_path / "portions" / "half.txt").stat().st_mtime_ns
    again = select_scans(index, val_scenes=["08"], fraction=0.5, split_file=split)
    assert again.train == first.train and (tmp_path / "portions" / "half.txt").stat().st_mtime_ns == stamp
    assert not split.exists()  # the stride rule writes no splits JSON
    with pytest.raises(TrainerError, match=r"half.txt was written for another training set .* delete .*portions"):
        select_scans(index, val_scenes=["01"], fraction=0.5, split_file=split)


def test_nuscenes_keeps_the_scene_nested_fractions(tiny_world, tmp_path: Path) -> None:
    scans = write_scans("nuscenes", tiny_world.dataroot, tmp_path / "scans", version=tiny_world.version).out
    runs = {}
    for spelling in ("0.01", "1%"):
        run = runs[spelling] = tmp_path / f"ft-{spelling}"
        _invoke("finetune", "--data", str(scans), "--out", str(run), "--init", "random", "--fraction", spelling,
                *TINY, "optim.epochs=1", "run.max_steps=1")
    splits = read_splits(scans / "label_splits.json")
    assert set(splits.splits) >= {0.01, 0.05, 0.1, 0.25, 1.0} and not (scans / "portions").exists()
    for run in runs.values():
        data = torch.load(run / "model.pt", weights_only=True)["data"]
        assert (data["portion"], data["portion_rule"]) == ("1%", "scene_nested")
        assert list(read_portion_file(run / "portion.txt").tokens) == splits.splits[0.01]
    _invoke("evaluate", "--data", str(scans), "--model", str(runs["1%"]), "--device", "cpu")
    doc = json.loads((runs["1%"] / "eval.json").read_text())
    assert doc["dataset"] == f"nuscenes/{tiny_world.version}" and doc["portion"] == "1%"
    assert doc["with_voting"] is not None and doc["voting_unavailable"] is None  # nuScenes has poses
