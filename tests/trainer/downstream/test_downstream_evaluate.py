"""`superflow-train evaluate`: scores equal a confusion matrix counted by hand; voting uses t-1 and t+1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from superflow.trainer.cli import main
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.evaluate import evaluate_model, predict_scan
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import train_downstream
from superflow.trainer.sparse.voxelize import voxelize
from tests.trained_checks import TrainedCheck
from tests.trainer.downstream.helpers import CLASS_NAMES, NO_AUGMENT, tiny_config, write_scans_folder


# The tests below need a non-trivial probe (every class partly right, voting changes some point): a
# trained precondition, so it must hold on any CPU (issue 16). Measured: per-class IoU 0.75 / 0.43 / 0.32
# and voting moves an IoU by 0.01 under every kernel x thread setting (benchmarks/trained_tests_matrix.py).
NONTRIVIAL_IOU = 0.05
VOTING_MOVES = 1e-4  # some IoU changes by more than this with voting


def train_probe(scans: Path, run: Path, seed: int = 0) -> Path:
    """A linear probe of a random tiny backbone, trained on scene-0000 into ``run``."""
    config = tiny_config("optim.epochs=30", "run.cache_features=true", "model.width_scale=0.25", f"run.seed={seed}",
                         *NO_AUGMENT)
    train_downstream(config, scans, run, mode="linear_probe", init="random", split_file=run.parent / "splits.json")
    return run


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """The trained preconditions of this module's tests, for `benchmarks/trained_tests_matrix.py`."""
    scans = write_scans_folder(workdir / "scans")
    result = evaluate_model(train_probe(scans, workdir / "probe" / "lp", seed), scans, sigma=0.3, device="cpu",
                            write=False)
    assert result.voted_iou is not None
    moved = float(np.abs(np.asarray(result.voted_iou) - np.asarray(result.iou)).max())
    return [TrainedCheck("least class IoU", float(np.min(result.iou)), NONTRIVIAL_IOU, above=True),
            TrainedCheck("largest IoU change by voting", moved, VOTING_MOVES, above=True)]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory, scans_master: Path) -> Path:
    """A linear probe of a random tiny backbone, trained on scene-0000 (its predictions vary by point)."""
    return train_probe(scans_master, tmp_path_factory.mktemp("trained") / "lp")


def _evaluate(data: Path, model: Path, *args: str) -> dict:
    result = CliRunner().invoke(main, ["evaluate", "--data", str(data), "--model", str(model), "--device", "cpu", *args])
    assert result.exit_code == 0, result.output
    return json.loads((model.parent / "eval.json").read_text())


def _val_scans(data: Path) -> list:
    index = load_scan_index(data)
    reader = ScanReader(index)
    return [reader.read(r.token) for r in index.scans if r.scene == "scene-0001"]


def test_constant_prediction_scores_as_counted_by_hand(trained: Path, scans_master: Path, tmp_path: Path) -> None:
    record = torch.load(trained / "model.pt", weights_only=True)
    head = record["state_dict"]["head"]
    weight = next(k for k in head if k.endswith("weight") and head[k].dim() == 2)
    head[weight].zero_()
    head[weight.replace("weight", "bias")].copy_(torch.tensor([0.0, 5.0, 0.0]))  # always "car" (id 2)
    torch.save(record, tmp_path / "model.pt")
    doc = _evaluate(scans_master, tmp_path / "model.pt")
    labels = np.concatenate([s.label for s in _val_scans(scans_master)])
    labelled = labels[labels > 0]
    # Every labelled point is predicted car: TP = #car, FP = #road + #pole, FN(car) = 0; road and pole
    # have TP = 0, so IoU 0. mIoU averages the three classes.
    car_iou = np.sum(labelled == 2) / labelled.size
    assert doc["without_voting"]["iou"] == pytest.approx({"road": 0.0, "car": car_iou, "pole": 0.0})
    assert doc["without_voting"]["miou"] == pytest.approx(car_iou / 3)
    assert doc["with_voting"]["miou"] == pytest.approx(car_iou / 3)
    assert doc["num_points"] == labels.size == 1200 and doc["num_labelled_points"] == labelled.size
    assert doc["num_scans"] == 3 and doc["val_scenes"] == ["scene-0001"]


def test_every_point_is_scored_through_the_voxel_inverse_index(trained: Path, scans_master: Path) -> None:
    doc = _evaluate(scans_master, trained / "model.pt", "--no-voting")
    model, _ = load_segmentation(trained)
    tp, fp, fn = np.zeros(4), np.zeros(4), np.zeros(4)
    for scan in _val_scans(scans_master):
        # Recompute the prediction of every point from the voxel logits, independently of evaluate.
        features = torch.zeros((len(scan.label), 2))
        features[:, 0] = torch.from_numpy(scan.intensity) * model.intensity_scale
        vox = voxelize(torch.from_numpy(scan.xyz), features, torch.tensor([0, len(scan.label)]), model.voxel)
        with torch.no_grad():
            voxel_pred = model.head(model.backbone(vox.to_sparse()).features).argmax(dim=1) + 1
        pred = voxel_pred[vox.inverse].numpy()
        for c in (1, 2, 3):
            keep = scan.label > 0
            tp[c] += np.sum((pred == c) & (scan.label == c))
            fp[c] += np.sum((pred == c) & (scan.label != c) & keep)
            fn[c] += np.sum((pred != c) & (scan.label == c))
    iou = {name: tp[c] / (tp[c] + fp[c] + fn[c]) for c, name in enumerate(CLASS_NAMES, start=1)}
    assert all(v > NONTRIVIAL_IOU for v in iou.values()) and len(set(iou.values())) == 3  # a non-trivial case
    assert doc["without_voting"]["iou"] == pytest.approx(iou)
    assert doc["without_voting"]["miou"] == pytest.approx(np.mean(list(iou.values())))
    assert doc["with_voting"] is None and doc["sigma"] is None


def test_voting_averages_the_neighbour_scans(trained: Path, scans_master: Path) -> None:
    model, _ = load_segmentation(trained)
    scans = _val_scans(scans_master)
    probs = [predict_scan(model, s, torch.device("cpu")) for s in scans]
    # The static world: point i of every scan is the same global point, so Algorithm 1 averages
    # P^{t-1}, P^t, P^{t+1} row by row (two scans at the scene ends).
    expected = [(probs[0] + probs[1]) / 2, (probs[0] + probs[1] + probs[2]) / 3, (probs[1] + probs[2]) / 2]
    meter_pred = np.concatenate([p.argmax(axis=1) + 1 for p in expected])
    labels = np.concatenate([s.label for s in scans])
    result = evaluate_model(trained, scans_master, sigma=0.3, device="cpu", write=False)
    assert result.mean_votes == pytest.approx(7 / 3)
    from superflow.trainer.eval.metrics import confusion_matrix, iou_per_class

    expected_iou = iou_per_class(confusion_matrix(meter_pred, labels.astype(np.int64), 4))[1:]
    np.testing.assert_allclose(result.voted_iou, expected_iou)
    assert np.abs(result.voted_iou - result.iou).max() > VOTING_MOVES  # voting changed something here
    # sigma 0: no neighbour is strictly closer than 0, so voting leaves the prediction alone.
    none = evaluate_model(trained, scans_master, sigma=0.0, device="cpu", write=False)
    assert none.mean_votes == pytest.approx(1.0) and none.voted_miou == pytest.approx(none.miou)


def test_sweep_and_bev_are_written(trained: Path, scans_master: Path) -> None:
    doc = _evaluate(scans_master, trained / "model.pt", "--sigma", "0.5", "--sweep", "0.0,1.0")
    assert [row["sigma"] for row in doc["sigma_sweep"]] == [0.0, 0.5, 1.0] and doc["sigma"] == 0.5
    with np.load(trained / "eval_bev.npz") as bev:
        assert bev["xyz"].shape == (400, 3) and bev["pred"].shape == bev["label"].shape == (400,)
