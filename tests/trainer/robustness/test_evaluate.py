"""`superflow-train evaluate --corruptions`: robustness.json, CE/RR/mCE/mRR from the stored mIoUs, the
reference evaluated on the same corrupted scans, the Robo3D table in `report`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from superflow.trainer.cli import main
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import train_downstream
from superflow.trainer.robustness.base import CORRUPTIONS_VERSION
from superflow.trainer.robustness.dataset import derive_rings, scan_context
from superflow.trainer.robustness.evaluate import evaluate_robustness
from superflow.trainer.robustness.reader import CorruptedReader
from superflow.trainer.robustness.table import corrupt, scan_seed
from tests.trainer.downstream.helpers import NO_AUGMENT, tiny_config, write_scans_folder

SPEC = "beam_missing:1,crosstalk:heavy,cross_sensor:moderate"
pytestmark = pytest.mark.slow  # trains two tiny models (~15 s) and evaluates them on corrupted scans


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(data, reference = random-init linear probe, model = a fine-tuned run), both tiny."""
    root = tmp_path_factory.mktemp("robust")
    data = write_scans_folder(root / "data")
    config = tiny_config("optim.epochs=4", "run.cache_features=true", *NO_AUGMENT)
    train_downstream(config, data, root / "ref", mode="linear_probe", init="random", split_file=root / "splits.json")
    train_downstream(tiny_config("optim.epochs=2", *NO_AUGMENT), data, root / "model", mode="finetune", init="random",
                     split_file=root / "splits.json")
    return data, root / "ref", root / "model"


def _cli(*args: str) -> str:
    result = CliRunner().invoke(main, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_evaluate_writes_ce_and_rr_from_the_stored_mious(runs: tuple[Path, Path, Path]) -> None:
    data, ref, model = runs
    _cli("evaluate", "--data", str(data), "--model", str(model), "--device", "cpu", "--corruptions", SPEC,
         "--reference", str(ref))
    doc = json.loads((model / "robustness.json").read_text())
    ref_doc = json.loads((ref / "robustness.json").read_text())  # the reference was evaluated on the same scans
    eval_doc = json.loads((model / "eval.json").read_text())
    assert doc["clean"]["miou"] == eval_doc["without_voting"]["miou"]
    assert doc["rings"] == "derived from elevation bins" and doc["seed"] == 1205
    pairs = [(r["corruption"], r["severity"]) for r in doc["results"]]
    assert pairs == [("beam_missing", "light"), ("crosstalk", "heavy"), ("cross_sensor", "moderate")]
    assert [(r["corruption"], r["severity"]) for r in ref_doc["results"]] == pairs
    for key, mode in (("miou", "without_voting"), ("voted_miou", "with_voting")):
        ce, rr = {}, {}
        clean = doc["clean"][key]
        for mine, theirs in zip(doc["results"], ref_doc["results"]):
            ce[mine["corruption"]] = (1 - mine[key]) / (1 - theirs[key])
            rr[mine["corruption"]] = mine[key] / clean
        metrics = doc["metrics"][mode]
        assert metrics["ce"] == pytest.approx(ce) and metrics["rr"] == pytest.approx(rr)
        assert metrics["mce"] == pytest.approx(np.mean(list(ce.values())))
        assert metrics["mrr"] == pytest.approx(np.mean(list(rr.values())))
    crosstalk = next(r for r in doc["results"] if r["corruption"] == "crosstalk")
    assert crosstalk["params"] == {"fraction": 0.05} and crosstalk["our_choice"] is True


def test_a_model_against_itself_has_ce_one_and_a_seed_fixes_the_scores(runs: tuple[Path, Path, Path]) -> None:
    data, ref, _ = runs
    first = evaluate_robustness(ref, data, [("crosstalk", "light")], reference=ref, device="cpu", write=False)
    second = evaluate_robustness(ref, data, [("crosstalk", "light")], device="cpu", write=False)
    assert first.scores["without_voting"].ce == pytest.approx({"crosstalk": 1.0})
    assert first.results == second.results


def test_the_reader_corrupts_each_scan_with_its_own_seed(runs: tuple[Path, Path, Path]) -> None:
    data, _, _ = runs
    index = load_scan_index(data)
    reader = ScanReader(index)
    token = index.scans[1].token
    corrupted = CorruptedReader(reader, "crosstalk", "heavy", seed=7).read(token)
    clean = reader.read(token)
    points = np.concatenate([clean.xyz, clean.intensity[:, None], derive_rings(clean.xyz, 32)[:, None]], axis=1)
    by_hand = corrupt(points.astype(np.float32), clean.label, name="crosstalk", severity="heavy",
                      context=scan_context(index.class_names, index.dataset),
                      rng=np.random.default_rng(scan_seed(7, "crosstalk", "heavy", token)))
    np.testing.assert_allclose(corrupted.xyz, by_hand.points[:, :3])
    np.testing.assert_array_equal(corrupted.label, by_hand.labels)
    assert int((corrupted.label != clean.label).sum()) <= int(0.05 * clean.label.size)


def test_report_prints_the_robo3d_table(runs: tuple[Path, Path, Path], tmp_path: Path) -> None:
    data, ref, model = runs
    _cli("evaluate", "--data", str(data), "--model", str(ref), "--device", "cpu")  # eval.json for the table
    output = _cli("report", "--runs", str(ref), str(model), "--out", str(tmp_path / "report"))
    assert "| #    | Initial     | Backbone   |" in output and "Fog" in output and "Sensor" in output
    rows = [line for line in output.splitlines() if line.startswith("| Full ") or line.startswith("| LP ")]
    assert len(rows) == 2
    assert "CE against ref" in output


def test_reference_needs_corruptions(runs: tuple[Path, Path, Path]) -> None:
    data, ref, model = runs
    result = CliRunner().invoke(main, ["evaluate", "--data", str(data), "--model", str(model), "--reference", str(ref)])
    assert result.exit_code != 0 and "--corruptions" in result.output


def test_a_reference_scored_with_older_corruptions_is_evaluated_again(runs: tuple[Path, Path, Path],
                                                                      caplog: pytest.LogCaptureFixture) -> None:
    data, ref, model = runs
    entries = [("crosstalk", "light")]
    evaluate_robustness(ref, data, entries, device="cpu")  # the reference's own robustness.json, current physics
    path = ref / "robustness.json"
    document = json.loads(path.read_text())
    assert document["corruptions_version"] == CORRUPTIONS_VERSION
    document["results"][0]["miou"] = 0.5  # a marker: reused scores give CE = (1 - m) / 0.5
    path.write_text(json.dumps(document))
    with caplog.at_level("INFO"):
        reused = evaluate_robustness(model, data, entries, reference=ref, device="cpu", write=False)
    assert "scores read from" in caplog.text
    mine = reused.results[entries[0]][0]
    assert reused.scores["without_voting"].ce["crosstalk"] == pytest.approx((1 - mine) / 0.5)
    document["corruptions_version"] = CORRUPTIONS_VERSION - 1  # scored before the physics changed
    path.write_text(json.dumps(document))
    caplog.clear()
    with caplog.at_level("INFO"):
        fresh = evaluate_robustness(model, data, entries, reference=ref, device="cpu", write=False)
    assert "evaluating it on the same corrupted scans" in caplog.text
    assert fresh.scores["without_voting"].ce["crosstalk"] != pytest.approx((1 - mine) / 0.5)
    assert json.loads(path.read_text())["corruptions_version"] == CORRUPTIONS_VERSION  # rewritten


def test_report_notes_say_exactly_what_ran_on_which_data(runs: tuple[Path, Path, Path], tmp_path: Path) -> None:
    data, ref, model = runs
    _cli("evaluate", "--data", str(data), "--model", str(ref), "--device", "cpu",
         "--corruptions", "crosstalk,beam_missing:light")  # the reference, scored without a reference of its own
    _cli("evaluate", "--data", str(data), "--model", str(model), "--device", "cpu",
         "--corruptions", "crosstalk,beam_missing:light", "--reference", str(ref))
    output = _cli("report", "--runs", str(ref), str(model), "--out", str(tmp_path / "report"))
    text = " ".join(output.split())
    # tiny-static data: Robo3D's corruptions at nuScenes-C's severities, not a nuScenes-C score
    assert "nuScenes-C's severities, applied to the tiny-static validation scans, so not a nuScenes-C score" in text
    assert "nuScenes-C, Robo3D protocol" not in text
    assert "beam missing (light), crosstalk (light, moderate, heavy)" in text
    assert "the validation scans of 1 scene (scene-0001) of tiny-static" in text
    assert "LP / Random init" not in text and "Random init / LP: " in text
    assert "the CE reference of Random init / Full (mCE 100 by definition)" in text
    random_row = next(line for line in output.splitlines() if line.startswith("| LP ") and "Random init" in line)
    assert random_row.split("|")[4].strip() == "100.00 / 100.00"  # mCE of the reference, as the demo shows it


def test_robustness_title_names_nuscenes_c_only_for_nuscenes_data() -> None:
    from superflow.trainer.report import robustness_title

    assert robustness_title(["nuscenes/v1.0-trainval"]).startswith("Robustness (nuScenes-C, Robo3D protocol")
    kitti = robustness_title(["semantickitti"])
    assert "not a nuScenes-C score" in kitti and "SemanticKITTI-C's own severities were not used" in kitti
    assert "not a nuScenes-C score" in robustness_title(["nuscenes/v1.0-mini", "semantickitti"])
