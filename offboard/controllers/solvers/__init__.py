"""Solver backends behind `OcpSolver`; `make_solver(name, spec)` picks one.

ipopt    the paper's configuration: IPOPT on the multiple-shooting NLP, to convergence
rti      real-time iteration: Gauss-Newton SQP (1-4 steps per period), sparse LDL'
rti-jit  the same, its linearisation and KKT solves compiled to C once and cached per
         problem hash (the default: the fastest; a start without a cached library compiles it)
"""

from __future__ import annotations

import warnings

from offboard.controllers.ocp import OcpSpec

SOLVERS = ("ipopt", "rti", "rti-jit")
DEFAULT_SOLVER = "rti-jit"


def make_solver(name: str, spec: OcpSpec):
    if name == "ipopt":
        from offboard.controllers.solvers.ipopt import IpoptSolver

        return IpoptSolver(spec)
    if name in ("rti", "rti-jit"):
        from offboard.controllers.solvers.codegen import CodegenError
        from offboard.controllers.solvers.rti import RtiSolver

        try:
            solver = RtiSolver(spec, jit=name == "rti-jit")
        except CodegenError as exc:  # no compiler: the same solver, interpreted, and say so
            warnings.warn(f"rti-jit unavailable ({exc}); using rti", RuntimeWarning, stacklevel=2)
            solver = RtiSolver(spec)
            solver.build_info["jit_error"] = str(exc)
            return solver
        solver.name = name
        return solver
    raise ValueError(f"unknown solver {name!r}; choose one of {', '.join(SOLVERS)}")
