"""Solver backends behind `OcpSolver`; `make_solver(name, spec)` picks one.

    ipopt   the paper's configuration: IPOPT on the multiple-shooting NLP, to convergence
    rti     real-time iteration: one Gauss-Newton SQP step per period, one hpipm QP
    rti-jit the same with the linearisation compiled to C (cached per problem hash)
"""

from __future__ import annotations

from offboard.controllers.ocp import OcpSpec

SOLVERS = ("ipopt", "rti", "rti-jit")


def make_solver(name: str, spec: OcpSpec):
    if name == "ipopt":
        from offboard.controllers.solvers.ipopt import IpoptSolver
        return IpoptSolver(spec)
    if name in ("rti", "rti-jit"):
        from offboard.controllers.solvers.rti import RtiSolver
        solver = RtiSolver(spec, jit=name == "rti-jit")
        solver.name = name
        return solver
    raise ValueError(f"unknown solver {name!r}; choose one of {', '.join(SOLVERS)}")
