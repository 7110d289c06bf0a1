"""A scenario lifted to the safe altitude: start and reference z move together, nothing else."""

from __future__ import annotations

import numpy as np

from flightspec import load_scenario
from flightspec.scenario import lifted
from flightspec.signals import MinJerkPath, Raised, SineSum, raised
from offboard.controllers.step_function import symbolic_reference
from tests.conftest import REPO


def test_the_paper_lifted_is_the_paper_higher_by_the_lift():
    paper = load_scenario(REPO / "config" / "scenarios" / "paper.toml")
    up = lifted(paper, 1.5)
    assert up.eta0 == (paper.eta0[0], paper.eta0[1], paper.eta0[2] + 1.5, paper.eta0[3])
    t = np.linspace(0.0, 60.0, 601)
    a, b = paper.reference.sample(t), up.reference.sample(t)
    np.testing.assert_allclose(b.eta[:, 2], a.eta[:, 2] + 1.5, atol=1e-12)
    np.testing.assert_array_equal(b.eta[:, [0, 1, 3]], a.eta[:, [0, 1, 3]])
    np.testing.assert_array_equal(b.eta_dot, a.eta_dot)
    np.testing.assert_array_equal(b.eta_ddot, a.eta_ddot)
    assert up.disturbance == paper.disturbance
    assert isinstance(up.reference.z, SineSum)  # still compiled into the controller's step
    assert symbolic_reference(up.reference, 0.0) is not None


def test_any_other_signal_is_raised_by_a_wrapper_with_the_same_derivatives():
    path = MinJerkPath((0.0, 5.0, 10.0), (1.0, 3.0, 2.0))
    up = raised(path, 2.0)
    assert isinstance(up, Raised)
    t = np.linspace(0.0, 10.0, 41)
    np.testing.assert_allclose(up.derivative(t, 0), path.derivative(t, 0) + 2.0)
    for order in (1, 2, 3):
        np.testing.assert_array_equal(up.derivative(t, order), path.derivative(t, order))
