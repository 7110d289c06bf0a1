"""The vectorised feed-forward (closed-form J^-1) against one numpy solve per node."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightspec import load_scenario
from offboard.config import load_config
from offboard.controllers import ControllerKind, ControlStack
from tests.conftest import CONFIG


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.3, -0.2, 0.1)])
def test_vectorised_feedforward_matches_per_node_solves(offset):
    cfg = load_config()
    vehicle = dataclasses.replace(cfg.vehicle, offset_m=offset)
    scenario = load_scenario(CONFIG / "scenarios" / "paper.toml")
    stack = ControlStack(ControllerKind.NOMINAL, vehicle, cfg.controller, scenario.reference)
    rng = np.random.default_rng(11)
    psi = rng.uniform(-4.0, 4.0, 31)
    eta_dot, eta_ddot = rng.normal(size=(31, 4)), rng.normal(size=(31, 4))
    # both are exact: they differ by rounding only
    np.testing.assert_allclose(
        stack.feedforward(psi, eta_dot, eta_ddot), stack.feedforward_model.per_node(psi, eta_dot, eta_ddot), atol=1e-12
    )
