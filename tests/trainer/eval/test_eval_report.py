"""The paper-style table text and the two PNG figures (written, then their size read back)."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError
from superflow.trainer.eval.report import (
    BEV_HEADER_PX,
    BEV_PANEL_PX,
    IOU_DPI,
    IOU_FIGSIZE,
    bev_legend_swatch,
    bev_size,
    paper_table,
    plot_bev,
    plot_per_class_iou,
)

NUSCENES_CLASSES = [
    "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle", "pedestrian", "traffic_cone",
    "trailer", "truck", "driveable_surface", "other_flat", "sidewalk", "terrain", "manmade", "vegetation",
]


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, which every PNG starts with."""
    header = path.read_bytes()[:24]
    assert header[:8] == b"\x89PNG\r\n\x1a\n" and header[12:16] == b"IHDR"
    return struct.unpack(">II", header[16:24])


def test_paper_table_text() -> None:
    rows = {
        "Random init": {"LP": 8.1, "1%": 30.3},
        "SuperFlow++": {"LP": 48.86, "LP +TV": 49.51, "1%": 49.56, "Full +TV": 77.29},
    }
    table = paper_table(rows, columns=("LP", "1%", "Full"))
    assert table == (
        "| Method      |            LP |        1% |      Full |\n"
        "| :---------- | ------------: | --------: | --------: |\n"
        "| Random init |      8.10 / — | 30.30 / — |         — |\n"
        "| SuperFlow++ | 48.86 / 49.51 | 49.56 / — | — / 77.29 |\n"
        "\n"
        "mIoU (%), each cell: without / with temporal voting; — : not run.\n"
    )


def test_paper_table_default_columns_and_typos() -> None:
    table = paper_table({"SLidR": {"5%": 55.0, "25%": None}})
    assert [cell.strip() for cell in table.splitlines()[0].split("|")[2:-1]] == ["LP", "1%", "5%", "10%", "25%", "Full"]
    assert "55.00 / —" in table
    with pytest.raises(ConfigError, match="unknown columns"):
        paper_table({"SLidR": {"1 %": 30.0}})


def test_per_class_iou_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ious = {"Random init": rng.random(16), "SuperFlow++": rng.random(16)}
    ious["Random init"][4] = np.nan
    path = plot_per_class_iou(ious, NUSCENES_CLASSES, tmp_path / "figs" / "iou.png")
    assert png_size(path) == (int(IOU_FIGSIZE[0] * IOU_DPI), int(IOU_FIGSIZE[1] * IOU_DPI))
    with pytest.raises(TrainerError):
        plot_per_class_iou({"x": np.zeros(3)}, NUSCENES_CLASSES, tmp_path / "bad.png")


def test_bev_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    angle = rng.uniform(-np.pi, np.pi, 20000)
    radius = rng.uniform(2, 45, 20000)
    xyz = np.stack([radius * np.cos(angle), radius * np.sin(angle), rng.normal(0, 1, 20000)], axis=1)
    label = np.clip((radius // 3).astype(np.int64), 0, 16)
    pred = np.where(rng.random(20000) < 0.8, label, rng.integers(1, 17, 20000))
    colors = (rng.random((17, 3)) * 255).astype(np.uint8)
    path = plot_bev(xyz, pred, label, colors, tmp_path / "bev.png", class_names=["ignore", *NUSCENES_CLASSES],
                    title="run lp, scan tok-1")
    assert png_size(path) == bev_size(17) == (3 * BEV_PANEL_PX, BEV_HEADER_PX + BEV_PANEL_PX + 3 * 24 + 12)
    image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    for class_id in range(17):  # the legend shows every class id in its own colour
        x, y = bev_legend_swatch(class_id)
        assert tuple(image[y, x]) == tuple(colors[class_id])
    assert (image[:BEV_HEADER_PX] < 128).any()  # the header line is written
    panels = image[BEV_HEADER_PX:BEV_HEADER_PX + BEV_PANEL_PX]
    wrong = np.all(panels[:, 2 * BEV_PANEL_PX:] == (230, 30, 30), axis=-1)
    assert wrong.sum() > 0
    bar = np.all(image[BEV_HEADER_PX + BEV_PANEL_PX - 17, :BEV_PANEL_PX - 1] == 0, axis=-1)
    assert np.flatnonzero(bar).tolist() == list(range(12, 12 + 120))  # 20 m at 600 px / 100 m
    with pytest.raises(TrainerError, match="colour"):
        plot_bev(xyz, pred + 20, label, colors, tmp_path / "bad.png")
