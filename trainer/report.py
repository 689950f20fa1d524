"""`build_report`: evaluated runs -> markdown tables shaped like the paper's Tables 2 and 3, and figures.

Each run folder holds ``eval.json`` (and ``eval_bev.npz``) from `downstream.evaluate`. A run fills one cell:

* row: "Random init" for ``--init random``, else "Pretrained: <pretraining run folder name>"; the
  footnotes name each pretrained row's teacher and superpixel backend, and say so when the teacher was
  the random-init demo teacher (a smoke test, not a paper result);
* column: its dataset's group (`trainer.eval.tables`: Table 2's nuScenes, KITTI, Waymo; Table 3's seven
  datasets), and "LP" for linear probing (all labels), else the portion: 1%, 5%, 10%, 25%, Half, Full;
* cell: mIoU (%) without / with temporal voting (`trainer.eval.report.paper_table`); "—" where not run,
  "n/a" after the slash where the data has no poses (a footnote says why).

Runs that also hold ``robustness.json`` (``evaluate --corruptions``) fill a second table shaped like the
paper's Robo3D table (`robustness_row`, `trainer.eval.report.robo3d_table`): mCE, mRR and each corruption's
mIoU averaged over its severities, without / with voting, and the CE reference named below it.

Files written to the output folder: ``results.md`` (the tables and footnotes), ``per_class_iou.png``
(per-class IoU bars, one bar per run; with runs of several datasets, one ``per_class_iou_<k>_<dataset>.png``
per dataset and class list) and ``bev_<k>_<run>.png`` (one validation scan per run, named with its run:
prediction | labels | errors, a scale bar, the error key and the class-colour legend,
`trainer.eval.report.plot_bev`).
"""

from __future__ import annotations

import colorsys
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.atomic import atomic_path
from superflow.schemas.errors import ConfigError
from superflow.trainer.documents import ROBUSTNESS
from superflow.trainer.downstream.evaluate import BEV_FILE, read_eval_json
from superflow.trainer.eval.report import NO_VOTE, plot_bev, plot_per_class_iou, robo3d_table
from superflow.trainer.eval.tables import Cell, dataset_group, render_tables
from superflow.trainer.robustness.evaluate import read_robustness_json
from superflow.trainer.robustness.dataset import is_kitti, is_nuscenes
from superflow.trainer.robustness.table import describe_entries

logger = logging.getLogger(__name__)

RANDOM_ROW = "Random init"
FRACTION_COLUMNS: dict[float, str] = {0.01: "1%", 0.05: "5%", 0.10: "10%", 0.25: "25%", 0.5: "Half", 1.0: "Full"}
DEMO_TEACHER_NOTE = (
    "pretrained against the random-init demo teacher (`demo-random-init`): its image features carry no "
    "learned knowledge, so this row measures the pipeline and the losses (with the superpixels used), "
    "not a paper result"
)


@dataclass(frozen=True)
class RunScores:
    """One evaluated run, placed in the table."""

    run_dir: Path
    row: str
    column: str
    miou: float | None
    voted_miou: float | None
    iou: NDArray[np.float64]
    class_names: tuple[str, ...]
    note: str | None
    dataset: str = ""
    voting_unavailable: str | None = None


@dataclass(frozen=True)
class Report:
    """The report's text (markdown) and the files written."""

    text: str
    files: tuple[Path, ...]


def row_name(init: dict[str, object]) -> str:
    """The table row of a run's ``init`` record."""
    if init.get("kind") == "random":
        return RANDOM_ROW
    path = Path(str(init.get("path")))
    return f"Pretrained: {path.parent.name or path.stem}"


def column_name(mode: str, fraction: float) -> str:
    """The table column of (mode, label fraction); ConfigError for a cell Tables 2 and 3 have not."""
    if mode == "linear_probe":
        if not math.isclose(fraction, 1.0):
            raise ConfigError(f"a linear probe on {fraction:g} of the labels has no Table 2 column (LP uses all labels)")
        return "LP"
    for value, name in FRACTION_COLUMNS.items():
        if math.isclose(fraction, value):
            return name
    raise ConfigError(f"label fraction {fraction:g} is not a column of Table 2 or 3; use one of {sorted(FRACTION_COLUMNS)}")


def _percent(value: float | None) -> float | None:
    return None if value is None else 100.0 * float(value)


def run_scores(run_dir: str | os.PathLike[str]) -> RunScores:
    """Read a run's eval.json into its table cell."""
    doc = read_eval_json(run_dir)
    names = tuple(doc["class_names"])
    plain, voted = doc["without_voting"], doc.get("with_voting")
    iou = np.array([np.nan if plain["iou"][n] is None else plain["iou"][n] for n in names], dtype=np.float64)
    init = doc["init"]
    note = None
    if init.get("kind") != "random":
        note = f"teacher `{init.get('teacher')}`, superpixels `{init.get('superpixel_backend')}`, " \
               f"{init.get('pretrain_steps')} pretraining steps ({init.get('path')})"
        if doc.get("demo_teacher"):
            note += "; " + DEMO_TEACHER_NOTE
    return RunScores(
        run_dir=Path(run_dir), row=row_name(init), column=column_name(doc["mode"], float(doc["fraction"])),
        miou=_percent(plain["miou"]), voted_miou=_percent(voted["miou"]) if voted else None,
        iou=iou, class_names=names, note=note, dataset=str(doc.get("dataset") or ""),
        voting_unavailable=doc.get("voting_unavailable"),
    )


def class_colors(num_ids: int) -> NDArray[np.uint8]:
    """(num_ids, 3) uint8 RGB: id 0 (ignore) black; class i an evenly spread hue (golden-ratio order) at
    one of three brightness / saturation steps in turn, so classes whose hues come close still differ."""
    colors = np.zeros((num_ids, 3), dtype=np.uint8)
    steps = ((0.8, 0.95), (1.0, 0.6), (0.45, 0.85))  # (saturation, value)
    for i in range(1, num_ids):
        hue = (i * 0.618033988749895) % 1.0
        saturation, value = steps[i % len(steps)]
        colors[i] = [round(255 * c) for c in colorsys.hsv_to_rgb(hue, saturation, value)]
    return colors


def _table(scores: Sequence[RunScores]) -> str:
    """Tables 2 and 3 (`trainer.eval.tables`), then one footnote per dataset that could not vote."""
    cells = [Cell(s.row, s.dataset, s.column, s.miou, NO_VOTE if s.voting_unavailable else s.voted_miou, str(s.run_dir))
             for s in scores]
    text = render_tables(cells, random_row=RANDOM_ROW)
    no_vote = {dataset_group(s.dataset)[1].title: s.voting_unavailable for s in scores if s.voting_unavailable}
    return text + "".join(f"- {title}: {reason}\n" for title, reason in sorted(no_vote.items()))


def _iou_plots(scores: Sequence[RunScores], out: Path) -> list[Path]:
    """``per_class_iou.png`` of the runs, or ``per_class_iou_<k>_<dataset>.png`` per dataset and class list."""
    groups: dict[tuple[str, tuple[str, ...]], list[RunScores]] = {}
    for s in scores:
        groups.setdefault((s.dataset.split("/")[0], s.class_names), []).append(s)
    paths = []
    for k, ((dataset, names), runs) in enumerate(groups.items()):
        name = "per_class_iou.png" if len(groups) == 1 else f"per_class_iou_{k}_{dataset or 'dataset'}.png"
        paths.append(plot_per_class_iou({f"{s.row} / {s.column}": s.iou for s in runs}, names, out / name))
    return paths


def _pct(value: float | None) -> float | None:
    return None if value is None else 100.0 * float(value)


def robustness_row(score: RunScores, referenced_by: Sequence[str] = ()) -> tuple[dict[str, object], str]:
    """The Robo3D-table row of an evaluated run with ``robustness.json``, and its footnote: the corruptions
    and severities run, the scans, the seed and the CE reference.

    Args:
        score: the run's table cell.
        referenced_by: the report's rows that use this run as their CE reference: its mCE is 100 by
            definition (every CE_i = 1), shown as such even when it was evaluated without ``--reference``.
    """
    doc = read_robustness_json(score.run_dir)
    metrics = doc["metrics"]
    plain, voted = metrics.get("without_voting", {}), metrics.get("with_voting", {})
    eval_doc = read_eval_json(score.run_dir)
    mce = (_pct(plain.get("mce")), _pct(voted.get("mce")))
    if mce[0] is None and referenced_by:
        mce = (100.0, 100.0 if voted else None)
    row: dict[str, object] = {
        "#": score.column, "Initial": score.row, "Backbone": str(eval_doc["init"].get("backbone")),
        "mCE": mce, "mRR": (_pct(plain.get("mrr")), _pct(voted.get("mrr"))),
    }
    columns: dict[str, list[tuple[float, float | None]]] = {}
    for result in doc["results"]:
        columns.setdefault(result["column"], []).append((result["miou"], result["voted_miou"]))
    for column, values in columns.items():
        plain_mean = sum(v[0] for v in values) / len(values)
        voted_mean = None if any(v[1] is None for v in values) else sum(float(v[1]) for v in values) / len(values)
        row[column] = (_pct(plain_mean), _pct(voted_mean))
    entries = [(r["corruption"], r["severity"]) for r in doc["results"]]
    note = (f"{score.row} / {score.column}: {describe_entries(entries)}; {_scenes(doc)} of {doc['dataset']}; "
            f"seed {doc['seed']}; {_reference_note(score.run_dir, doc.get('reference'), referenced_by)}"
            f"{'; ring ids derived from elevation' if doc['rings'] != 'stored' else ''}")
    return row, note


def _scenes(doc: dict[str, object]) -> str:
    scenes = [str(s) for s in doc["val_scenes"]]  # type: ignore[attr-defined]
    shown = ", ".join(scenes[:3]) + (", ..." if len(scenes) > 3 else "")
    return f"the validation scans of {len(scenes)} scene{'s' if len(scenes) != 1 else ''} ({shown})"


def _reference_note(run_dir: Path, reference: str | None, referenced_by: Sequence[str]) -> str:
    if reference is not None and Path(reference).resolve() == run_dir.resolve():
        return "CE reference: itself (mCE 100 by definition)"
    if reference is not None:
        return f"CE against {Path(reference).name}"
    if referenced_by:
        return f"the CE reference of {', '.join(referenced_by)} (mCE 100 by definition)"
    return "no CE reference (no mCE)"


def robustness_title(datasets: Sequence[str]) -> str:
    """The robustness table's heading: "nuScenes-C" only when every row's scans are nuScenes data."""
    names = ", ".join(sorted(set(datasets)))
    if all(is_nuscenes(d) for d in datasets):
        return (f"Robustness (nuScenes-C, Robo3D protocol: corruptions of the {names} validation scans; "
                "each row's note says which corruptions and severities ran):")
    kitti = "; SemanticKITTI-C's own severities were not used" if any(is_kitti(d) for d in datasets) else ""
    return (f"Robustness (Robo3D's corruptions at nuScenes-C's severities, applied to the {names} validation "
            f"scans, so not a nuScenes-C score{kitti}; each row's note says which corruptions and severities ran):")


def robustness_section(scores: Sequence[RunScores]) -> str:
    """The Robo3D-shaped table of the runs with robustness.json, its title and one note per row ("" if none)."""
    robust = [s for s in scores if (s.run_dir / ROBUSTNESS.file).is_file()]
    if not robust:
        return ""
    docs = {s.run_dir: read_robustness_json(s.run_dir) for s in robust}
    referenced: dict[Path, list[str]] = {}
    for s in robust:
        reference = docs[s.run_dir].get("reference")
        if reference is not None and Path(reference).resolve() != s.run_dir.resolve():
            referenced.setdefault(Path(reference).resolve(), []).append(f"{s.row} / {s.column}")
    rows = [robustness_row(s, referenced.get(s.run_dir.resolve(), ())) for s in robust]
    title = robustness_title([str(d["dataset"]) for d in docs.values()])
    return "\n".join([title, "", robo3d_table([row for row, _ in rows]).rstrip(), *(f"- {n}" for _, n in rows), ""])


def build_report(run_dirs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str]) -> Report:
    """Write results.md, per_class_iou.png and one BEV PNG per run into ``out_dir``; see the module docstring."""
    if not run_dirs:
        raise ConfigError("build_report needs at least one evaluated run folder")
    scores = [run_scores(run) for run in run_dirs]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    notes = sorted({f"- {s.row}: {s.note}" for s in scores if s.note})
    text = "\n".join([_table(scores), *notes, ""]) if notes else _table(scores)
    robust = robustness_section(scores)
    if robust:
        text += "\n" + robust
    results = out / "results.md"
    with atomic_path(results) as tmp:
        tmp.write_text("# Semantic segmentation (mIoU %)\n\n" + text, encoding="utf-8")
    files = [results, *_iou_plots(scores, out)]
    for k, s in enumerate(scores):
        colors = class_colors(len(s.class_names) + 1)
        bev = s.run_dir / BEV_FILE
        if not bev.is_file():
            logger.warning("%s: no %s (evaluate it again to draw its bird's-eye view)", s.run_dir, BEV_FILE)
            continue
        with np.load(bev) as arrays:
            title = f"run {s.run_dir.name} ({s.row} / {s.column}), scan {arrays['token']}, prediction without voting"
            files.append(plot_bev(arrays["xyz"], arrays["pred"], arrays["label"], colors,
                                  out / f"bev_{k}_{s.run_dir.name}.png", class_names=("ignore", *s.class_names), title=title))
    logger.info("report of %d runs in %s", len(scores), out)
    return Report(text=text, files=tuple(files))
