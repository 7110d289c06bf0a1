"""`offboard` command line: one subcommand per module in offboard/commands/.

Each module exposes `register(subparsers)` (adds its parser and sets `func`) so this
file stays the one place that wires the CLI, without knowing any subcommand's details.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from quadsim.spec import SpecError

SUBCOMMANDS = ("experiment", "run", "bench", "identify", "watch", "record", "plot", "router", "impair")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="offboard", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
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
