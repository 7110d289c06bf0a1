"""The one rule for every directory a command writes into: never replace someone's results.

`offboard experiment --out`, `offboard run --report` and `offboard plot --out` refuse a
directory that already holds what they would write, unless `--force` is given; they check
before any file is touched (and before any flight), so a refused command changes nothing."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightspec import SpecError

REPORT_FILES = ("results.json", "*.csv", "*.csv.part", "*.png")
FIGURE_FILES = ("*.png",)


def add_force_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--force", action="store_true", help="replace the files of an earlier run in the output directory"
    )


def check_writable(out: Path, option: str, force: bool, patterns=REPORT_FILES) -> None:
    """SpecError (exit 2) when `out` is a file, or already holds files matching `patterns`
    and `force` is off."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SpecError(f"{option} {out}: exists and is not a directory")
    if force or not out.is_dir():
        return
    found = sorted({p.name for pattern in patterns for p in out.glob(pattern)})
    if found:
        shown = ", ".join(found[:4]) + (f" and {len(found) - 4} more" if len(found) > 4 else "")
        raise SpecError(
            f"{option} {out}: already holds {shown} from an earlier run; "
            f"pick another directory or add --force to replace them"
        )
