"""`superflow-train report` on run folders with known eval.json values: the Table 3 shape beside Table 2,
"n/a" and a footnote where a dataset cannot vote, one per-class figure per dataset."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from superflow.trainer.cli import main
from superflow.trainer.documents import EVAL
from superflow.trainer.eval.tables import TABLE3_CAPTION

PRETRAINED = {"kind": "pretrained", "path": "/runs/superflow-pp/backbone.pt", "backbone": "minkunet34",
              "teacher": "dinov2_vitb14", "superpixel_backend": "onnx", "pretrain_steps": 1000}
RANDOM = {"kind": "random", "path": None, "backbone": "minkunet34"}
NO_POSES = "cannot vote: semanticstf has no poses (its scans folder /data/stf records poses = 'none')"
ROOT = Path(__file__).resolve().parents[2]
EXAMPLE_MARKER = "<!-- table3-example -->"


def write_run(root: Path, name: str, *, dataset: str, classes: list[str], fraction: float, init: dict,
              miou: float, voted: float | None, unavailable: str | None = None, mode: str = "finetune") -> Path:
    run = root / name
    run.mkdir(parents=True)
    iou = {c: miou for c in classes}
    EVAL.write(run / EVAL.file, {
        "model": str(run / "model.pt"), "data": f"/data/{dataset}", "mode": mode, "fraction": fraction,
        "dataset": dataset, "init": init, "demo_teacher": False, "class_names": classes, "val_scenes": ["08"],
        "num_scans": 10, "num_points": 1000, "num_labelled_points": 900,
        "without_voting": {"miou": miou, "iou": iou},
        "with_voting": None if voted is None else {"miou": voted, "iou": {c: voted for c in classes}},
        "sigma": None if voted is None else 0.3, "mean_votes": None, "sigma_sweep": [],
        "voting_unavailable": unavailable,
    })
    return run


def _cells(text: str, row: str, nth: int) -> list[str]:
    line = [line for line in text.splitlines() if line.startswith(f"| {row} ")][nth]
    return [c.strip() for c in line.strip("|").split("|")]


def test_report_prints_table3_beside_table2(tmp_path: Path) -> None:
    kitti, poss, stf = ["car", "road"], ["person", "rider", "car"], [f"c{i}" for i in range(19)]
    runs = [
        write_run(tmp_path, "kitti-rand", dataset="semantickitti", classes=kitti, fraction=0.01, init=RANDOM,
                  miou=0.395, voted=0.401),
        write_run(tmp_path, "poss-rand-half", dataset="semanticposs", classes=poss, fraction=0.5, init=RANDOM,
                  miou=0.4626, voted=0.47),
        write_run(tmp_path, "poss-pre-full", dataset="semanticposs", classes=poss, fraction=1.0, init=PRETRAINED,
                  miou=0.5713, voted=0.5801),
        write_run(tmp_path, "stf-pre-half", dataset="semanticstf", classes=stf, fraction=0.5, init=PRETRAINED,
                  miou=0.5675, voted=None, unavailable=NO_POSES),
    ]
    out = tmp_path / "report"
    result = CliRunner().invoke(main, ["report", "--runs", *map(str, runs), "--out", str(out)])
    assert result.exit_code == 0, result.output
    text = (out / "results.md").read_text()
    assert text.startswith("# Semantic segmentation (mIoU %)\n\n| Method")
    assert _cells(text, "Method", 0) == ["Method", "KITTI 1%"]  # Table 2: the group a run fills
    assert _cells(text, "Random init", 0) == ["Random init", "39.50 / 40.10"]
    assert TABLE3_CAPTION in text and text.index("KITTI 1%") < text.index(TABLE3_CAPTION) < text.index("ScriKITTI 1%")
    random, pretrained = _cells(text, "Random init", 1), _cells(text, "Pretrained: superflow-pp", 0)
    assert random[5:7] == ["46.26 / 47.00", "—"] and pretrained[5:7] == ["—", "57.13 / 58.01"]
    assert pretrained[7:9] == ["56.75 / n/a", "—"] and set(random[1:5] + random[7:]) == {"—"}
    assert f"- SemSTF: {NO_POSES}" in text
    assert "- Pretrained: superflow-pp: teacher `dinov2_vitb14`, superpixels `onnx`, 1000 pretraining steps" in text
    assert text.split("\n\n", 1)[1].strip() in result.output  # printed as written, less the title
    names = sorted(p.name for p in out.iterdir())
    assert names == ["per_class_iou_0_semantickitti.png", "per_class_iou_1_semanticposs.png",
                     "per_class_iou_2_semanticstf.png", "results.md"]  # no eval_bev.npz here, so no BEV


def _example_runs(root: Path) -> list[Path]:
    poss, stf = ["person", "rider", "car"], [f"c{i}" for i in range(19)]
    return [
        write_run(root, "poss-rand-half", dataset="semanticposs", classes=poss, fraction=0.5, init=RANDOM,
                  miou=0.4626, voted=0.47),
        write_run(root, "poss-pre-full", dataset="semanticposs", classes=poss, fraction=1.0, init=PRETRAINED,
                  miou=0.5713, voted=0.5801),
        write_run(root, "stf-pre-half", dataset="semanticstf", classes=stf, fraction=0.5, init=PRETRAINED,
                  miou=0.5675, voted=None, unavailable=NO_POSES),
    ]


@pytest.mark.parametrize("doc", ["README.md", "docs/DATASETS.md"])
def test_the_documented_table3_example_is_what_report_prints(doc: str, tmp_path: Path) -> None:
    text = (ROOT / doc).read_text()
    assert text.count(EXAMPLE_MARKER) == 1, f"{doc} must hold exactly one {EXAMPLE_MARKER}"
    match = re.match(r"\s*```text\n(.*?)\n```", text.split(EXAMPLE_MARKER, 1)[1], re.DOTALL)
    assert match, f"{doc}: a ```text block must follow {EXAMPLE_MARKER}"
    result = CliRunner().invoke(main, ["report", "--runs", *map(str, _example_runs(tmp_path)), "--out",
                                       str(tmp_path / "report")])
    assert result.exit_code == 0, result.output
    printed = result.output.split("\n- Pretrained: ")[0].rstrip("\n")  # the tables and the no-poses footnote
    assert match.group(1) == printed


def test_one_dataset_report_keeps_table2_and_its_figure_name(tmp_path: Path) -> None:
    classes = ["road", "car"]
    runs = [write_run(tmp_path, "lp", dataset="nuscenes/v1.0-mini", classes=classes, fraction=1.0, init=RANDOM,
                      miou=0.1173, voted=0.1217, mode="linear_probe"),
            write_run(tmp_path, "old", dataset="", classes=classes, fraction=0.25, init=RANDOM, miou=0.2, voted=0.21)]
    out = tmp_path / "report"
    result = CliRunner().invoke(main, ["report", "--runs", str(runs[0]), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert result.output.startswith("| Method      |            LP | 1% | 5% | 10% | 25% | Full |\n")
    assert "| Random init | 11.73 / 12.17 |  — |  — |   — |   — |    — |" in result.output
    assert TABLE3_CAPTION not in result.output and (out / "per_class_iou.png").is_file()
    # An eval.json written before eval.json named its dataset: a group of its own, Table 2's columns.
    result = CliRunner().invoke(main, ["report", "--runs", str(runs[1]), "--out", str(tmp_path / "old-report")])
    assert result.exit_code == 0, result.output
    assert "| Random init |  — |  — |  — |   — | 20.00 / 21.00 |    — |" in result.output
