"""Solver backends behind `OcpSolver`; `make_solver(name, spec)` picks one."""

from __future__ import annotations

from offboard.controllers.ocp import OcpSpec

SOLVERS = ("ipopt",)


def make_solver(name: str, spec: OcpSpec):
    if name == "ipopt":
        from offboard.controllers.solvers.ipopt import IpoptSolver
        return IpoptSolver(spec)
    raise ValueError(f"unknown solver {name!r}; choose one of {', '.join(SOLVERS)}")
