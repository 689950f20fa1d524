"""`--help` of every command that takes config keys points to docs/CONFIG.md, never to a Python class."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from superflow.cli import pipeline_main
from superflow.trainer.cli import main as trainer_main


@pytest.mark.parametrize("main, command", [
    (pipeline_main, "run"),
    (trainer_main, "pretrain"),
    (trainer_main, "linear-probe"),
    (trainer_main, "finetune"),
    (trainer_main, "ablate"),
])
def test_help_points_to_the_config_reference(main, command: str) -> None:
    result = CliRunner().invoke(main, [command, "--help"], terminal_width=200)
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    assert "docs/CONFIG.md" in text
    assert not re.search(r"superflow\.\w+\.[\w.]*Config\b", text), text
