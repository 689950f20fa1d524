"""A pipeline run whose stderr is not a terminal logs progress lines instead of drawing bars."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from dag_toy_stages import DATASET, ToyConfig, toy_graph, toy_units
from superflow.pipeline.dag import RunOptions, run_pipeline


def test_a_run_into_a_log_has_progress_lines_and_no_escape_codes(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO, logger="superflow.progress"):
        run_pipeline(toy_graph(), toy_units(), config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                     options=RunOptions(scheduler="sync", progress=True))
    err = capfd.readouterr().err
    assert "\r" not in err and "\x1b[" not in err  # tqdm redraws
    lines = [r.getMessage() for r in caplog.records if r.name == "superflow.progress"]
    assert sorted(line.split(",")[0] for line in lines) == [f"{s}: 10/10 sample (100%)" for s in ("double", "report", "total")]
