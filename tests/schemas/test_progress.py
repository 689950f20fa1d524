"""Progress: a bar on a terminal, periodic log lines (no escape codes) anywhere else."""

from __future__ import annotations

import io
import logging

import pytest
from tqdm import tqdm

from superflow.schemas.progress import LogProgress, progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_terminal_gets_a_bar_anything_else_log_lines() -> None:
    assert isinstance(progress_bar(total=3, stream=_Terminal()), tqdm)
    assert isinstance(progress_bar(total=3, stream=io.StringIO()), LogProgress)
    disabled = progress_bar(total=3, stream=io.StringIO(), enabled=False)
    assert isinstance(disabled, tqdm) and disabled.disable


def test_log_lines_come_once_per_interval_and_at_close(caplog: pytest.LogCaptureFixture) -> None:
    clock = _Clock()
    bar = LogProgress(total=10, desc="features", unit="sample", interval_s=30.0, clock=clock)
    with caplog.at_level(logging.INFO, logger="superflow.progress"):
        for _ in range(4):
            clock.now += 10.0
            bar.update(1)  # logs at t = 30 s only
        bar.set_postfix(quarantined=1, refresh=False)
        clock.now += 10.0
        bar.update(6)
        bar.close()
        bar.close()  # a second close logs nothing
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ["features: 3/10 sample (30%), 0.10 sample/s",
                     "features: 10/10 sample (100%), 0.20 sample/s, quarantined=1"]
