"""Both programs' `--help`: every option has help text and shows its default; `--version` works.

Walks every subcommand's parser (so an option added later is held to the same rule)."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from offboard.cli import build_parser as offboard_parser
from quadsim.cli_help import mentions_default, version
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
    parser.format_help()    # renders (a stray % in a help string would raise here)


def test_controller_option_is_explained():
    run = PARSERS["offboard run"]
    (action,) = [a for a in run._actions if "--controller" in a.option_strings]
    assert "observer" in action.help and "adaptive" in action.help
    assert "(default: adaptive_mod)" in run.format_help().replace("\n", " ").replace("  ", " ") or \
        "adaptive_mod" in run._get_formatter()._expand_help(action)


@pytest.mark.parametrize("module", ["offboard.cli", "sitl_plant.cli"])
def test_version(module):
    out = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    prog = "offboard" if module == "offboard.cli" else "sitl-plant"
    assert out.stdout.strip() == f"{prog} {version()}"
    assert version()[0].isdigit()    # installed: the package's version, not "unknown"
