"""Both programs' `--help`: every option has help text and shows its default; `--version` works.

Walks every subcommand's parser (so an option added later is held to the same rule)."""

from __future__ import annotations

import argparse

import pytest

from flightspec.cli_help import mentions_default, version
from offboard.cli import build_parser as offboard_parser
from sitl_plant.cli import build_parser as plant_parser


def _parsers():
    top = offboard_parser()
    yield "offboard", top
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"offboard {name}", sub
    yield "sitl-plant", plant_parser()


PARSERS = dict(_parsers())


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_option_has_help_and_its_default(name):
    parser = PARSERS[name]
    missing_help, missing_default = [], []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            continue
        label = "/".join(action.option_strings) or action.dest
        if not action.help:
            missing_help.append(label)
        elif not mentions_default(parser, action):
            missing_default.append(label)
    assert not missing_help, f"{name}: options without help text: {missing_help}"
    assert not missing_default, f"{name}: options whose help shows no default: {missing_default}"
    parser.format_help()  # renders (a stray % in a help string would raise here)


def test_controller_option_is_explained():
    run = PARSERS["offboard run"]
    (action,) = [a for a in run._actions if "--controller" in a.option_strings]
    assert "observer" in action.help and "adaptive" in action.help
    assert "(default: adaptive_mod)" in run.format_help().replace("\n", " ").replace(
        "  ", " "
    ) or "adaptive_mod" in run._get_formatter()._expand_help(action)


@pytest.mark.parametrize("prog", ["offboard", "sitl-plant"])
def test_version(prog, capsys):
    parser = offboard_parser() if prog == "offboard" else plant_parser()
    with pytest.raises(SystemExit) as done:
        parser.parse_args(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"{prog} {version()}"
    assert version()[0].isdigit()  # installed: the package's version, not "unknown"
