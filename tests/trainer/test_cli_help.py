"""Every `superflow-train` option says what it does and its default; every --config names its own section."""

from __future__ import annotations

import re
from pathlib import Path

import click
import pytest

from superflow.trainer.cli import main

CONFIG_MD = Path(__file__).resolve().parents[2] / "docs" / "CONFIG.md"
COMMANDS = sorted(main.commands)


def _options(name: str) -> list[click.Option]:
    return [p for p in main.commands[name].params if isinstance(p, click.Option) and p.name != "help"]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_a_description_and_shows_its_default(name: str) -> None:
    for option in _options(name):
        assert option.help and option.help.strip(), f"{name} {option.opts[0]} has no help text"
        has_default = option.default is not None and not option.is_flag and not option.required
        if has_default:
            assert option.show_default or "[default" in option.help, f"{name} {option.opts[0]} hides its default"


@pytest.mark.parametrize("name", COMMANDS)
def test_config_help_points_at_the_commands_own_section(name: str) -> None:
    config = [o for o in _options(name) if o.name == "config_path"]
    if not config:
        return
    sections = re.findall(r"^## `(.+)`$", CONFIG_MD.read_text(encoding="utf-8"), flags=re.MULTILINE)
    match = re.search(r"docs/CONFIG\.md, `([^`]+)`", config[0].help or "")
    assert match, f"{name} --config does not name a docs/CONFIG.md section"
    assert match.group(1) in sections
    assert name in match.group(1).replace("superflow-train ", "").split(" / ")


def test_every_command_has_a_summary() -> None:
    for name in COMMANDS:
        assert (main.commands[name].help or "").strip(), f"{name} has no docstring"
