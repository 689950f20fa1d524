"""Reports of a downstream evaluation: the paper-style results table and two figures.

* `paper_table`: a markdown table shaped like the paper's Table 2 (rows: "Random init" and each
  pretrained variant; columns: linear probing and the label fractions), each cell "without / with"
  temporal voting (Sec. 4.4), e.g. ``48.86 / 49.51``; `trainer.eval.tables` lays out Tables 2 and 3
  with it.
* `plot_per_class_iou`: grouped bars of per-class IoU, one group per class, one bar per model.
* `plot_bev`: a bird's-eye view of one scan: prediction | ground truth | errors, side by side, with
  the run and scan named, a scale bar, the error panel's key and the class-colour legend.
* `robo3d_table`: a markdown table shaped like the paper's Robo3D (nuScenes-C) table: mCE, mRR and the
  eight corruptions' mIoU per model.

Drawing is the only side effect here. matplotlib is imported lazily, through its object API and the Agg
canvas (no pyplot: no global figure state, no GUI backend); the BEV is rasterised with numpy + OpenCV.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

PAPER_COLUMNS: tuple[str, ...] = ("LP", "1%", "5%", "10%", "25%", "Full")
TV_SUFFIX = " +TV"
"""A row key ``"1% +TV"`` holds the score of column ``"1%"`` with temporal voting."""
MISSING = "—"
NO_VOTE = "n/a"
"""A "with voting" score given as this string prints as it: the run could not vote (its data has no poses)."""
IOU_FIGSIZE = (12.0, 4.5)
IOU_DPI = 100
BEV_PANEL_PX = 600
BEV_HEADER_PX = 40
BEV_LEGEND_COLUMNS = 8
BEV_LEGEND_ROW_PX = 24
BEV_LEGEND_PAD_PX = 12
_SWATCH_PX = 14
_ERROR_COLORS = {"ignored": (40, 40, 40), "correct": (170, 170, 170), "wrong": (230, 30, 30)}


def _format(value: float | str | None) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return MISSING
    return f"{value:.2f}"


def _cell(plain: float | None, voted: float | str | None) -> str:
    if plain is None and voted is None:
        return MISSING
    return f"{_format(plain)} / {_format(voted)}"


def paper_table(
    rows: Mapping[str, Mapping[str, float | str | None]], columns: Sequence[str] = PAPER_COLUMNS
) -> str:
    """Markdown table of mIoU scores (in percent, as the paper prints them), one row per model.

    Args:
        rows: model name -> {column: mIoU without voting, column + TV_SUFFIX: mIoU with voting}; a key
            left out or ``None`` (or NaN) prints as "—", `NO_VOTE` as itself (and the legend says what it
            means). Pass ``100 * SegmentationMeter.miou()``.
        columns: column names in order (Table 2: LP, 1%, 5%, 10%, 25%, Full; `trainer.eval.tables` builds
            Table 3's).
    Returns:
        The table text: a header, an alignment line, one line per row, and a one-line legend.
    Raises:
        ConfigError: a row key is neither a column nor a column + " +TV" (a typo would drop a score).
    """
    known = set(columns) | {f"{column}{TV_SUFFIX}" for column in columns}
    for name, scores in rows.items():
        unknown = sorted(set(scores) - known)
        if unknown:
            raise ConfigError(f"row {name!r} has unknown columns {unknown}; known: {list(columns)} (+{TV_SUFFIX!r})")
    header = ["Method", *columns]
    body = [[name, *(_cell(scores.get(c), scores.get(f"{c}{TV_SUFFIX}")) for c in columns)] for name, scores in rows.items()]
    widths = [max(len(line[i]) for line in [header, *body]) for i in range(len(header))]
    align = [":" + "-" * (widths[0] - 1)] + ["-" * (w - 1) + ":" for w in widths[1:]]

    def line(cells: Sequence[str]) -> str:
        padded = [cells[0].ljust(widths[0])] + [cell.rjust(width) for cell, width in zip(cells[1:], widths[1:])]
        return "| " + " | ".join(padded) + " |"

    legend = "mIoU (%), each cell: without / with temporal voting; — : not run."
    if any(value == NO_VOTE for scores in rows.values() for value in scores.values()):
        legend = legend[:-1] + f"; {NO_VOTE} : cannot vote (the dataset has no poses)."
    return "\n".join([line(header), line(align), *(line(cells) for cells in body), "", legend]) + "\n"


def plot_per_class_iou(
    ious: Mapping[str, NDArray[np.floating]], class_names: Sequence[str], path: str | os.PathLike[str]
) -> Path:
    """Grouped bar chart of per-class IoU: one group per class, one bar per model, as a PNG.

    Args:
        ious: model name -> (K,) IoU in [0, 1] per class, in the order of ``class_names`` (drop the
            ignore class first: ``meter.iou()[1:]``). NaN (class never seen) draws no bar.
        class_names: K class names.
        path: the PNG to write; its size is IOU_FIGSIZE x IOU_DPI pixels (1200 x 450).
    Returns:
        The PNG path.
    """
    if not ious:
        raise TrainerError("plot_per_class_iou needs at least one model's IoUs")
    for name, values in ious.items():
        if np.asarray(values).shape != (len(class_names),):
            raise TrainerError(f"IoUs of {name!r} must have shape ({len(class_names)},); got {np.asarray(values).shape}")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=IOU_FIGSIZE, dpi=IOU_DPI)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot(1, 1, 1)
    positions = np.arange(len(class_names), dtype=np.float64)
    width = 0.8 / len(ious)
    for rank, (name, values) in enumerate(ious.items()):
        heights = 100.0 * np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0)
        miou = 100.0 * float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
        axes.bar(positions - 0.4 + (rank + 0.5) * width, heights, width, label=f"{name} (mIoU {miou:.1f})")
    axes.set_xticks(positions, list(class_names), rotation=40, ha="right", fontsize=8)
    axes.set_ylabel("IoU (%)")
    axes.set_ylim(0, 100)
    axes.set_xlim(-0.6, len(class_names) - 0.4)
    axes.grid(axis="y", alpha=0.3)
    # Above the axes, so the legend never hides a tall bar.
    axes.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=min(len(ious), 4), frameon=False)
    figure.tight_layout()
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(final, format="png")
    logger.info("wrote per-class IoU plot %s", final)
    return final


def _rasterise(
    uv: NDArray[np.int64], colors: NDArray[np.uint8], order: NDArray[np.int64], size: int
) -> NDArray[np.uint8]:
    """Paint 2x2-pixel dots in ``order`` (later points on top) on a white RGB panel."""
    panel = np.full((size, size, 3), 255, dtype=np.uint8)
    for du in (0, 1):
        for dv in (0, 1):
            u = np.clip(uv[order, 0] + du, 0, size - 1)
            v = np.clip(uv[order, 1] + dv, 0, size - 1)
            panel[v, u] = colors[order]
    return panel


def plot_bev(
    xyz: NDArray[np.floating],
    pred: NDArray[np.integer],
    label: NDArray[np.integer],
    class_colors: NDArray[np.integer],
    path: str | os.PathLike[str],
    *,
    extent_m: float = 50.0,
    ignore_index: int | None = 0,
    class_names: Sequence[str] = (),
    title: str = "",
) -> Path:
    """Bird's-eye view of one scan: prediction, ground truth and errors side by side, as a PNG.

    Layout (`bev_size`): a header line (``title``, the orientation), the three panels, each with a scale
    bar, the error panel with its key (red: wrong, light grey: correct, dark grey: no label, not
    scored), and below them the class-colour legend (id and name of every class id).

    Args:
        xyz: (N, 3) float, the scan in its LiDAR frame (x forward is drawn up, y left is drawn left).
        pred: (N,) integer predicted class ids.
        label: (N,) integer ground-truth class ids (``ignore_index`` is drawn dark in the error panel).
        class_colors: (C, 3) uint8 RGB colour of every class id.
        path: the PNG to write, `bev_size` (C) pixels.
        extent_m: half-width of the square drawn around the sensor, in metres.
        ignore_index: label id without a ground truth.
        class_names: names of ids 0..C-1 for the legend (default: the ids alone).
        title: what the figure shows, e.g. the run and the scan token.
    Returns:
        The PNG path.
    """
    import cv2

    points, pred, label, colors = _bev_inputs(xyz, pred, label, class_colors, extent_m)
    size = BEV_PANEL_PX
    scale = size / (2.0 * extent_m)
    inside = (np.abs(points[:, 0]) < extent_m) & (np.abs(points[:, 1]) < extent_m)
    # Image rows grow downwards and columns rightwards: forward (+x) is up, left (+y) is left.
    uv = np.stack([(extent_m - points[:, 1]) * scale, (extent_m - points[:, 0]) * scale], axis=1).astype(np.int64)
    order = np.flatnonzero(inside)[np.argsort(points[inside, 2], kind="stable")]
    error, accuracy = _errors(pred, label, inside, ignore_index)
    panels = []
    for title_text, panel_colors in (("prediction", colors[pred]), ("ground truth", colors[label]),
                                     (f"errors (acc {100 * accuracy:.1f}%)", error)):
        panel = _rasterise(uv, panel_colors, order, size)
        _text(panel, title_text, (10, 24), 0.7, 2)
        _scale_bar(panel, scale, extent_m)
        panel[:, -1] = 0  # a thin separator between panels
        panels.append(panel)
    _error_key(panels[2])
    names = list(class_names) or [str(i) for i in range(colors.shape[0])]
    header = np.full((BEV_HEADER_PX, 3 * size, 3), 255, dtype=np.uint8)
    _text(header, f"{title}{' - ' if title else ''}bird's-eye view, forward up, {2 * extent_m:g} m across", (10, 26), 0.6, 1)
    image = np.concatenate([header, np.concatenate(panels, axis=1), _class_legend(names, colors, 3 * size)], axis=0)
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(final), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise TrainerError(f"could not write {final}; check the folder is writable and the name ends in .png")
    logger.info("wrote BEV plot %s", final)
    return final


def bev_size(num_ids: int) -> tuple[int, int]:
    """(width, height) in pixels of `plot_bev`'s PNG for ``num_ids`` class ids (the legend grows with them)."""
    rows = -(-num_ids // BEV_LEGEND_COLUMNS)
    return 3 * BEV_PANEL_PX, BEV_HEADER_PX + BEV_PANEL_PX + rows * BEV_LEGEND_ROW_PX + BEV_LEGEND_PAD_PX


def bev_legend_swatch(class_id: int) -> tuple[int, int]:
    """(x, y) pixel at the centre of class ``class_id``'s legend swatch in `plot_bev`'s PNG."""
    row, column = divmod(class_id, BEV_LEGEND_COLUMNS)
    x = column * (3 * BEV_PANEL_PX // BEV_LEGEND_COLUMNS) + 10 + _SWATCH_PX // 2
    y = BEV_HEADER_PX + BEV_PANEL_PX + BEV_LEGEND_PAD_PX // 2 + row * BEV_LEGEND_ROW_PX + BEV_LEGEND_ROW_PX // 2
    return x, y


def _text(image: NDArray[np.uint8], text: str, origin: tuple[int, int], scale: float, thickness: int) -> None:
    import cv2

    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thickness, cv2.LINE_AA)


def _scale_bar(panel: NDArray[np.uint8], px_per_m: float, extent_m: float) -> None:
    """A black bar of a round length (about a fifth of the view) at the panel's bottom left, labelled."""
    metres = next((m for m in (100, 50, 20, 10, 5, 2, 1) if m <= 0.4 * extent_m), 1)
    length = int(round(metres * px_per_m))
    bottom = panel.shape[0] - 16
    panel[bottom - 3:bottom + 1, 12:12 + length] = 0
    _text(panel, f"{metres:g} m", (12, bottom - 8), 0.5, 1)


def _error_key(panel: NDArray[np.uint8]) -> None:
    """The error panel's key, bottom right: what red, light grey and dark grey mean."""
    entries = (("wrong", "wrong"), ("correct", "correct"), ("ignored", "no label (not scored)"))
    for row, (key, text) in enumerate(entries):
        y = panel.shape[0] - 16 - 22 * (len(entries) - 1 - row)
        panel[y - _SWATCH_PX:y, 380:380 + _SWATCH_PX] = _ERROR_COLORS[key]
        _text(panel, text, (380 + _SWATCH_PX + 6, y - 2), 0.5, 1)


def _class_legend(names: Sequence[str], colors: NDArray[np.uint8], width: int) -> NDArray[np.uint8]:
    """The strip under the panels: a swatch, the id and the name of every class id, in rows."""
    num_ids = colors.shape[0]
    height = bev_size(num_ids)[1] - BEV_HEADER_PX - BEV_PANEL_PX
    strip = np.full((height, width, 3), 255, dtype=np.uint8)
    for class_id in range(num_ids):
        x, y = bev_legend_swatch(class_id)
        y -= BEV_HEADER_PX + BEV_PANEL_PX
        half = _SWATCH_PX // 2
        strip[y - half:y + half, x - half:x + half] = colors[class_id]
        name = names[class_id] if class_id < len(names) else str(class_id)
        _text(strip, f"{class_id} {name}", (x + half + 6, y + 5), 0.45, 1)
    return strip


def _bev_inputs(
    xyz: NDArray[np.floating], pred: NDArray[np.integer], label: NDArray[np.integer],
    class_colors: NDArray[np.integer], extent_m: float,
) -> tuple[NDArray[np.float64], NDArray[np.integer], NDArray[np.integer], NDArray[np.uint8]]:
    """`plot_bev`'s inputs as (N, 3) float64 points, flat ids and uint8 colours, or the error that stops it."""
    points = np.asarray(xyz, dtype=np.float64)
    pred, label = np.asarray(pred).reshape(-1), np.asarray(label).reshape(-1)
    colors = np.asarray(class_colors)
    if points.ndim != 2 or points.shape[1] != 3 or pred.shape[0] != points.shape[0] or label.shape != pred.shape:
        raise TrainerError(f"xyz (N, 3), pred (N,) and label (N,) must agree; got {points.shape}, {pred.shape}, {label.shape}")
    if colors.ndim != 2 or colors.shape[1] != 3:
        raise TrainerError(f"class_colors must be (C, 3) RGB; got {colors.shape}")
    for name, ids in (("pred", pred), ("label", label)):
        if ids.size and (int(ids.min()) < 0 or int(ids.max()) >= colors.shape[0]):
            raise TrainerError(f"{name} ids must lie in [0, {colors.shape[0]}) to have a colour")
    if not extent_m > 0:
        raise ConfigError(f"extent_m must be positive; got {extent_m}")
    return points, pred, label, colors.astype(np.uint8)


def _errors(
    pred: NDArray[np.integer], label: NDArray[np.integer], inside: NDArray[np.bool_], ignore_index: int | None
) -> tuple[NDArray[np.uint8], float]:
    """(N, 3) colours of the error panel (wrong, correct, ignored) and the accuracy of the labelled points
    drawn (NaN when none is)."""
    error = np.empty((pred.shape[0], 3), dtype=np.uint8)
    error[:] = _ERROR_COLORS["wrong"]
    error[pred == label] = _ERROR_COLORS["correct"]
    if ignore_index is not None:
        error[label == ignore_index] = _ERROR_COLORS["ignored"]
    labelled = label != ignore_index if ignore_index is not None else np.ones_like(pred, dtype=bool)
    accuracy = float((pred == label)[labelled & inside].mean()) if (labelled & inside).any() else float("nan")
    return error, accuracy


ROBO3D_CORRUPTIONS: tuple[str, ...] = ("Fog", "Rain", "Snow", "Blur", "Beam", "Cross", "Echo", "Sensor")
ROBO3D_HEAD: tuple[str, ...] = ("#", "Initial", "Backbone", "mCE", "mRR", *ROBO3D_CORRUPTIONS, "Average")


def robo3d_table(rows: Sequence[Mapping[str, object]]) -> str:
    """Markdown table shaped like the paper's Robo3D table (Table 7: nuScenes-C), one row per model.

    Args:
        rows: each {"#": "LP" | "Full" | ..., "Initial": name, "Backbone": name, "mCE": (without, with),
            "mRR": (...), and for each of ROBO3D_CORRUPTIONS: (mIoU without, with voting) averaged over the
            severities evaluated}, in percent; a column left out or None prints "—". "Average" is the mean
            of the corruption columns present.
    Returns:
        The table text with a one-line legend.
    """
    body = []
    for row in rows:
        unknown = sorted(set(row) - set(ROBO3D_HEAD))
        if unknown:
            raise ConfigError(f"Robo3D row has unknown columns {unknown}; known: {list(ROBO3D_HEAD)}")
        cells = [str(row.get(key, MISSING)) for key in ROBO3D_HEAD[:3]]
        for key in ("mCE", "mRR", *ROBO3D_CORRUPTIONS):
            pair = row.get(key)
            cells.append(_cell(*pair) if isinstance(pair, tuple) else MISSING)  # type: ignore[arg-type]
        present = [row[c] for c in ROBO3D_CORRUPTIONS if isinstance(row.get(c), tuple)]
        average = [None if not present or any(p[i] is None for p in present)  # type: ignore[index]
                   else sum(float(p[i]) for p in present) / len(present) for i in (0, 1)]  # type: ignore[index]
        cells.append(_cell(average[0], average[1]) if present else MISSING)
        body.append(cells)
    header = list(ROBO3D_HEAD)
    widths = [max(len(line[i]) for line in [header, *body]) for i in range(len(header))]
    align = [":" + "-" * (w - 1) if i < 3 else "-" * (w - 1) + ":" for i, w in enumerate(widths)]

    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(c.ljust(w) if i < 3 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths))) + " |"

    legend = ("mCE (lower is better), mRR and mIoU (%): each cell without / with temporal voting; a corruption "
              "cell is its mIoU averaged over the severities run; Rain = wet ground; — : not run.")
    return "\n".join([line(header), line(align), *(line(c) for c in body), "", legend]) + "\n"
