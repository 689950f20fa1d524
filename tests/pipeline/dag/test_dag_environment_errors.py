"""An OSError inside a stage is an environment problem (full or read-only disk, lost mount), reported
in one line (DiskError) without a traceback, never as "This is a bug"."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from dag_toy_stages import DATASET, DOUBLE, REPORT, TOTAL, ToyConfig, toy_units
from superflow.pipeline.dag import RunOptions, StageContext, build_graph, run_pipeline
from superflow.pipeline.dag.stage import Stage
from superflow.pipeline.base.errors import DiskError


def run_total_disk_full(ctx: StageContext) -> dict[str, object]:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), "/data/out/work/stages/total/x.npz")


def test_an_oserror_is_an_environment_error_not_a_bug(tmp_path: Path) -> None:
    total = Stage("total", TOTAL.version, TOTAL.inputs, TOTAL.outputs, run_total_disk_full, config_keys=TOTAL.config_keys)
    graph = build_graph((DOUBLE, total, REPORT), external_inputs=("dataset",))
    with pytest.raises(DiskError) as caught:
        run_pipeline(graph, toy_units(), config=ToyConfig(), out_dir=tmp_path, externals={"dataset": DATASET},
                     options=RunOptions(scheduler="sync", progress=False))
    message = str(caught.value)
    assert "No space left on device" in message and "/data/out/work/stages/total/x.npz" in message
    assert "free some space" in message and "run the same command again" in message
    assert "This is a bug" not in message and "Traceback" not in message
