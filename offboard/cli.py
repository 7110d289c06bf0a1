"""`offboard` command line: one subcommand per module in offboard/commands/.

Each module exposes `register(subparsers)` (adds its parser and sets `func`) so this
file stays the one place that wires the CLI, without knowing any subcommand's details.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from flightspec import SpecError
from flightspec.cli_help import HelpFormatter, add_version

SUBCOMMANDS = (
    "experiment",
    "run",
    "bench",
    "identify",
    "watch",
    "record",
    "plot",
    "report",
    "router",
    "impair",
    "goto",
    "hold",
    "land",
    "send_trajectory",
)


class _Parser(argparse.ArgumentParser):
    """Every subcommand's parser: its help shows each option's default (flightspec.cli_help)."""

    def __init__(self, *args, formatter_class=HelpFormatter, **kwargs):
        if formatter_class in (argparse.HelpFormatter, argparse.RawDescriptionHelpFormatter):
            formatter_class = HelpFormatter
        super().__init__(*args, formatter_class=formatter_class, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="offboard", description=__doc__.splitlines()[0])
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"offboard.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SpecError as exc:
        print(f"offboard: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("offboard: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
