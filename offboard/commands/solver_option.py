"""The `--solver NAME` option, shared by every subcommand that runs the NMPC
(`offboard experiment`, `offboard run`): one definition, so the choices and the help agree."""

from __future__ import annotations

import argparse
from dataclasses import replace

from offboard.config import OffboardConfig
from offboard.controllers.solvers import SOLVERS


def add_solver_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solver",
        choices=SOLVERS,
        default=None,
        help="NMPC solver backend (default: the config's [controller] solver); 'ipopt' is the paper's configuration",
    )


def apply_solver(config: OffboardConfig, args: argparse.Namespace) -> OffboardConfig:
    """The config with --solver applied (unchanged when the option was not given)."""
    name = getattr(args, "solver", None)
    if not name:
        return config
    return replace(config, controller=replace(config.controller, solver=name))
