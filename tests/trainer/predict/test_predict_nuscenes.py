"""`predict --format nuscenes-lidarseg` scored by the nuscenes-devkit's own lidarseg evaluator equals `evaluate`.

A tiny synthetic world in the real nuScenes format (2 scenes), its scans folder written by the
pipeline, a linear probe trained on scene-0001; `evaluate` scores scene-0002, `predict` writes its
results folder, and the devkit's `LidarSegEval` (reading our .bin files and the world's own lidarseg
labels through its own class mapper) must give the same mIoU and per-class IoU, without and with temporal
voting, and its `validate_submission` must accept the folder. The world's scene names are not the official
split's, so the devkit's split lookup (`get_samples_in_eval_set`) is pointed at scene-0002's samples; the
rest of the devkit runs as shipped.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

pytest.importorskip("nuscenes")
import nuscenes.eval.lidarseg.evaluate as devkit_evaluate  # noqa: E402
import nuscenes.eval.lidarseg.validate_submission as devkit_validate  # noqa: E402
from nuscenes.nuscenes import NuScenes  # noqa: E402

from superflow.pipeline.run.scans import write_scans  # noqa: E402
from superflow.synth.config import tiny_config as world_config  # noqa: E402
from superflow.synth.generate import generate_world  # noqa: E402
from superflow.trainer.cli import main  # noqa: E402
from superflow.trainer.downstream.evaluate import EvalResult, evaluate_model  # noqa: E402
from superflow.trainer.downstream.train import train_downstream  # noqa: E402
from tests.trainer.downstream.helpers import NO_AUGMENT, tiny_config  # noqa: E402

pytestmark = pytest.mark.slow  # a 2-scene world, its scans, a tiny probe (~9% mIoU): ~1 min on one core
VAL = "scene-0002"
VERSION = "v1.0-trainval"


class World:
    def __init__(self, root: Path) -> None:
        self.dataroot = root / "world"
        generate_world(replace(world_config(self.dataroot), scenes=2))
        self.scans = write_scans("nuscenes", self.dataroot, root / "scans", version=VERSION).out
        config = tiny_config("optim.epochs=60", "run.cache_features=true", f"data.val_scenes=[{VAL}]", *NO_AUGMENT)
        self.model = train_downstream(config, self.scans, root / "lp", mode="linear_probe", init="random").model_path
        self.scores: EvalResult = evaluate_model(self.model, self.scans, device="cpu", write=False)
        self.nusc = NuScenes(version=VERSION, dataroot=str(self.dataroot), verbose=False)
        scene = next(s for s in self.nusc.scene if s["name"] == VAL)
        self.val_samples, token = [], scene["first_sample_token"]
        while token:
            self.val_samples.append(token)
            token = self.nusc.get("sample", token)["next"]


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> World:
    return World(tmp_path_factory.mktemp("predict_nuscenes"))


def _predict(world: World, out: Path, *extra: str) -> str:
    result = CliRunner().invoke(main, ["predict", "--data", str(world.scans), "--model", str(world.model),
                                       "--format", "nuscenes-lidarseg", "--out", str(out), "--dataroot",
                                       str(world.dataroot), "--split", "val", "--scenes", VAL, "--device", "cpu",
                                       "--no-progress", *extra])
    assert result.exit_code == 0, result.output
    return result.output


def _devkit_scores(world: World, out: Path, monkeypatch: pytest.MonkeyPatch) -> dict:
    monkeypatch.setattr(devkit_evaluate, "get_samples_in_eval_set", lambda nusc, eval_set: list(world.val_samples))
    monkeypatch.setattr(devkit_validate, "get_samples_in_eval_set", lambda nusc, eval_set: list(world.val_samples))
    devkit_validate.validate_submission(world.nusc, str(out), "val")  # asserts the layout, meta, counts, range
    return devkit_evaluate.LidarSegEval(world.nusc, str(out), "val").evaluate()


def _assert_same(devkit: dict, miou: float, iou: np.ndarray, names: tuple[str, ...]) -> None:
    assert devkit["miou"] == pytest.approx(miou, abs=1e-6)
    for name, ours in zip(names, iou):
        theirs = devkit["iou_per_class"][name]
        assert (math.isnan(theirs) and math.isnan(ours)) or theirs == pytest.approx(ours, abs=1e-6), name


@pytest.mark.parametrize("voting", [False, True])
def test_the_devkit_scores_the_results_folder_as_evaluate_does(world: World, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch, voting: bool) -> None:
    out = tmp_path / "results"
    text = _predict(world, out, *(["--voting"] if voting else []))
    assert f"nuscenes-lidarseg: {len(world.val_samples)} scans" in text
    files = sorted((out / "lidarseg" / "val").iterdir())
    assert len(files) == len(world.val_samples) == world.scores.num_scans
    assert sum(p.stat().st_size for p in files) == world.scores.num_points  # one uint8 per point
    meta = json.loads((out / "val" / "submission.json").read_text())["meta"]
    assert meta == {"use_camera": False, "use_lidar": True, "use_radar": False, "use_map": False, "use_external": False}
    devkit = _devkit_scores(world, out, monkeypatch)
    if voting:
        _assert_same(devkit, world.scores.voted_miou, world.scores.voted_iou, world.scores.class_names)
    else:
        _assert_same(devkit, world.scores.miou, world.scores.iou, world.scores.class_names)
    # a real score, not an empty folder's NaN; no trained figure asserted (it moves across CPUs, issue 16)
    assert np.isfinite(devkit["miou"]) and 0.0 < devkit["miou"] <= 1.0


def test_meta_values_are_set_and_checked(world: World, tmp_path: Path) -> None:
    _predict(world, tmp_path / "a", "--meta", "use_external=true")
    assert json.loads((tmp_path / "a" / "val" / "submission.json").read_text())["meta"]["use_external"] is True
    bad = CliRunner().invoke(main, ["predict", "--data", str(world.scans), "--model", str(world.model), "--format",
                                    "nuscenes-lidarseg", "--out", str(tmp_path / "b"), "--dataroot",
                                    str(world.dataroot), "--split", "val", "--meta", "use_gps=true"])
    assert bad.exit_code != 0 and "meta holds only" in bad.output and not (tmp_path / "b").exists()


@pytest.mark.parametrize(("drop", "message"), [
    ("--dataroot", "pass --dataroot"),
    ("--split", "pass --split"),
])
def test_what_the_format_needs_is_asked_for(world: World, tmp_path: Path, drop: str, message: str) -> None:
    args = {"--data": str(world.scans), "--model": str(world.model), "--format": "nuscenes-lidarseg",
            "--out": str(tmp_path / "r"), "--dataroot": str(world.dataroot), "--split": "val"}
    del args[drop]
    result = CliRunner().invoke(main, ["predict", *[x for kv in args.items() for x in kv]])
    assert result.exit_code != 0 and message in result.output
    assert not (tmp_path / "r").exists()


def test_points_not_in_the_files_order_are_refused(world: World, tmp_path: Path) -> None:
    scans = Path(shutil.copytree(world.scans, tmp_path / "scans"))
    group = zarr.open_group(scans / "scans" / "scan-00001.zarr", mode="r+")  # scene-0002's group
    xyz = group["points/xyz"][...]
    xyz[[0, 1]] = xyz[[1, 0]]  # two points of its first scan swap places
    group["points/xyz"][...] = xyz
    result = CliRunner().invoke(main, ["predict", "--data", str(scans), "--model", str(world.model), "--format",
                                       "nuscenes-lidarseg", "--out", str(tmp_path / "r"), "--dataroot",
                                       str(world.dataroot), "--split", "val", "--scenes", VAL, "--device", "cpu"])
    assert result.exit_code != 0 and "not" in result.output and "in its order" in result.output


def test_a_non_empty_out_and_the_other_format_are_refused(world: World, tmp_path: Path) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "old.bin").write_bytes(b"x")
    base = ["predict", "--data", str(world.scans), "--model", str(world.model), "--dataroot", str(world.dataroot)]
    result = CliRunner().invoke(main, [*base, "--format", "nuscenes-lidarseg", "--split", "val", "--out",
                                       str(tmp_path / "r")])
    assert result.exit_code != 0 and "not an empty folder" in result.output
    result = CliRunner().invoke(main, [*base, "--format", "semantickitti", "--out", str(tmp_path / "k")])
    assert result.exit_code != 0 and "nuscenes" in result.output.lower() and not (tmp_path / "k").exists()
