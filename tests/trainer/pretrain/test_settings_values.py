"""Non-finite trainer values are refused when the config is read (the generic float check)."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.cli import main
from superflow.trainer.settings import PretrainConfig


@pytest.mark.parametrize("override, key", [
    ("loss.temperature=inf", "loss.temperature"),
    ("optim.lr=nan", "optim.lr"),
    ("optim.weight_decay=nan", "optim.weight_decay"),
    ("loss.d2s_weight=nan", "loss.d2s_weight"),
])
def test_nonfinite_values_are_refused_on_read(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"config key '{key}' must be a finite number"):
        resolve_config(PretrainConfig, None, [override])


def test_pretrain_command_says_so_in_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["pretrain", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "optim.lr=nan"])
    assert result.exit_code != 0
    assert "Error: config key 'optim.lr' must be a finite number, got nan" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "run").exists()
