"""Every `superflow-pipeline` option says what it does and its default (an option whose absence only
turns something off is listed below with what its absence means); every command has a summary."""

from __future__ import annotations

import click
import pytest
from click.testing import CliRunner

from superflow.cli import pipeline_main

COMMANDS = sorted(pipeline_main.commands)

# (command, option): what leaving the option out means. Every other option shows a default.
ABSENT_MEANS_OFF = {
    ("inspect", "--png"): "no PNG is written",
    ("run", "--config"): "no YAML file: the defaults plus KEY=VALUE arguments",
    ("run", "--stage"): "every stage",
    ("run", "--from-stage"): "from the first stage",
    ("run", "--to-stage"): "to the last stage",
    ("run", "--limit"): "every keyframe",
}


def _options(name: str) -> list[click.Option]:
    return [p for p in pipeline_main.commands[name].params if isinstance(p, click.Option) and p.name != "help"]


def _default(name: str, option: click.Option) -> object:
    return option.get_default(click.Context(pipeline_main.commands[name]), call=False)


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_has_a_description_and_shows_its_default(name: str) -> None:
    for option in _options(name):
        where = f"superflow-pipeline {name} {option.opts[0]}"
        assert option.help and option.help.strip(), f"{where} has no help text"
        if option.is_flag or option.required or option.multiple or (name, option.opts[0]) in ABSENT_MEANS_OFF:
            continue
        if _default(name, option) is None:
            assert "[default: " in option.help, f"{where} has no default and does not say what its absence means"
        else:
            assert option.show_default or "[default" in option.help, f"{where} hides its default"


def test_the_off_list_names_real_options() -> None:
    for name, opt in ABSENT_MEANS_OFF:
        assert any(opt in o.opts for o in _options(name)), (name, opt)


def test_every_command_has_a_summary() -> None:
    for name in COMMANDS:
        assert (pipeline_main.commands[name].help or "").strip(), f"{name} has no docstring"


def test_scans_help_sends_run_options_to_run() -> None:
    text = " ".join(CliRunner().invoke(pipeline_main, ["scans", "--help"], terminal_width=200).output.split())
    own = {opt for o in _options("scans") for opt in o.opts}
    assert "--limit" not in own and "use that `run` form for --limit" in text


def test_demo_help_shows_the_generator_defaults() -> None:
    from superflow.synth.config import SynthConfig

    synth = SynthConfig(out=".")
    text = " ".join(CliRunner().invoke(pipeline_main, ["demo", "--help"], terminal_width=200).output.split())
    assert f"LiDAR firings per revolution [default: {synth.azimuth_steps}" in text
    assert f"WIDTHxHEIGHT [default: {synth.image_width}x{synth.image_height}" in text
