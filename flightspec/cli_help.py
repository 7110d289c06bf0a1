"""Help text shared by both programs (`offboard`, `sitl-plant`): every option shows its default,
and `--version` names the installed package. Here because offboard and sitl_plant never import
each other."""

from __future__ import annotations

import argparse
import os
import re
from importlib import metadata
from pathlib import Path

PACKAGE = "offboard-nmpc"
# actions whose default says nothing a user needs (flags, --help, --version, sub-commands)
_NO_DEFAULT = (
    argparse._StoreTrueAction,
    argparse._StoreFalseAction,
    argparse._StoreConstAction,
    argparse._CountAction,
    argparse._HelpAction,
    argparse._VersionAction,
    argparse._SubParsersAction,
)


def version() -> str:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def _shown(value) -> str:
    if isinstance(value, Path):
        try:
            return os.path.relpath(value) if Path.cwd() in value.resolve().parents else str(value)
        except ValueError:
            return str(value)
    if isinstance(value, tuple) and len(value) == 2 and isinstance(value[0], str) and isinstance(value[1], int):
        return f"{value[0]}:{value[1]}"  # HOST:PORT
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return str(value)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps descriptions as written and appends "(default: X)" to an option's help unless
    the help already says what the default is (options whose default is None must say it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text and "default:" not in text.replace("%(default)", ""):
            # "... (%(default)s)" reads as a bare value: say it is the default
            shown = _shown(action.default).replace("%", "%%") if isinstance(action.default, Path) else None
            return re.sub(
                r"(?:default\s*)?%\(default\)([sdgfr])",
                lambda m: f"default: {shown if shown is not None else '%(default)' + m.group(1)}",
                text,
            )
        if (
            "default" in text.lower()
            or isinstance(action, _NO_DEFAULT)
            or not action.option_strings
            or action.default is None
            or action.default is argparse.SUPPRESS
        ):
            return text
        return f"{text} (default: {_shown(action.default).replace('%', '%%')})"


def add_version(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {version()}", help="print the program's version and exit"
    )


def mentions_default(parser: argparse.ArgumentParser, action: argparse.Action) -> bool:
    """Whether `--help` tells the user this option's default (for the test that holds every option to it)."""
    if isinstance(action, _NO_DEFAULT) or not action.option_strings or action.required:
        return True
    return "default" in parser._get_formatter()._expand_help(action).lower() if action.help else False
