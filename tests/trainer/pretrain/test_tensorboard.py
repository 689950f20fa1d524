"""TensorBoard event files beside metrics.csv: the same rows, purged on resume, absent without the package."""

from __future__ import annotations

import builtins
import csv
from pathlib import Path
from typing import Any

import pytest

from superflow.trainer.pretrain import metrics_log
from superflow.trainer.pretrain.loop import pretrain
from superflow.trainer.pretrain.metrics_log import TENSORBOARD_DIR, MetricsLog, open_tensorboard, scalar_tag
from tests.trainer.pretrain.pretrain_helpers import tiny_config


def scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar series of the run's event files, as TensorBoard itself loads them."""
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / TENSORBOARD_DIR))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_tags_group_losses_and_training_columns() -> None:
    assert scalar_tag("loss_total") == "loss/total" and scalar_tag("samples_per_s") == "train/samples_per_s"


def test_rows_become_scalars_and_resume_purges_later_steps(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    log = MetricsLog(tmp_path / "metrics.csv")
    for step in (1, 2, 3):
        log.append({"step": step, "epoch": 0, "lr": 0.1 * step, "loss_total": 10.0 - step, "loss_d2s": None})
    log.close()
    assert scalars(tmp_path)["loss/total"] == [(1, 9.0), (2, 8.0), (3, 7.0)]
    assert "loss/d2s" not in scalars(tmp_path)  # a switched-off term has no series (empty CSV cell)

    resumed = MetricsLog(tmp_path / "metrics.csv", resume_step=1)  # steps 2 and 3 were after the checkpoint
    resumed.append({"step": 2, "epoch": 0, "lr": 0.5, "loss_total": 1.5})
    resumed.close()
    series = scalars(tmp_path)
    assert series["loss/total"] == [(1, 9.0), (2, 1.5)]
    assert [s for s, _ in series["train/lr"]] == [1, 2]


def test_pretraining_writes_event_files_beside_metrics_csv(semantic_data: Path, tmp_path: Path) -> None:
    pytest.importorskip("tensorboard")
    run = tmp_path / "run"
    pretrain(tiny_config("run.max_steps=2"), semantic_data, run)
    with (run / "metrics.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    series = scalars(run)
    assert [s for s, _ in series["loss/total"]] == [1, 2]
    assert [v for _, v in series["loss/total"]] == pytest.approx([float(r["loss_total"]) for r in rows], rel=1e-5)
    assert {"loss/spatial", "loss/d2s", "loss/itl", "loss/ctl", "train/lr", "train/data_wait_share"} <= set(series)


def test_without_the_package_nothing_is_written_and_nothing_fails(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_tensorboard(name: str, *args: Any, **kwargs: Any) -> Any:
        if name.startswith("torch.utils.tensorboard") or name.startswith("tensorboard"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tensorboard)
    assert open_tensorboard(tmp_path) is None
    log = metrics_log.MetricsLog(tmp_path / "metrics.csv")
    log.append({"step": 1, "epoch": 0, "loss_total": 1.0})
    log.close()
    assert not (tmp_path / TENSORBOARD_DIR).exists() and (tmp_path / "metrics.csv").is_file()
