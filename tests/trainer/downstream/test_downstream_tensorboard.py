"""The downstream commands write their metrics rows as TensorBoard scalars too (where installed)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from superflow.trainer.downstream.train import train_downstream
from tests.trainer.downstream.helpers import tiny_config
from tests.trainer.pretrain.test_tensorboard import scalars


def test_finetune_writes_event_files_beside_metrics_csv(scans_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    result = train_downstream(tiny_config("optim.epochs=1"), scans_dir, tmp_path / "ft", mode="finetune",
                              init="random")
    with (tmp_path / "ft" / "metrics.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    series = scalars(tmp_path / "ft")
    assert [s for s, _ in series["loss/total"]] == list(range(1, result.steps + 1)) == [int(r["step"]) for r in rows]
    assert [v for _, v in series["loss/ce"]] == pytest.approx([float(r["loss_ce"]) for r in rows], rel=1e-5)
    assert {"loss/lovasz", "train/accuracy", "train/lr_head", "train/lr_backbone"} <= set(series)
