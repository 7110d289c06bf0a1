"""The NMPC does not turn to move: with M's yaw column bound to the offset (docs/derivation.md,
departure 1b) a position error alone asks for no yaw rate. With eq. (4)'s printed column
(xi2 = xi4 = 1 acting at a = b = 0) the same state asks for a yaw rate of order 1 rad/s, which
turns the heading away from the reference's."""

from __future__ import annotations

import numpy as np

from flightspec import load_scenario
from offboard.config import DEFAULT_CONFIG, load_config
from offboard.controllers import ControllerKind, ControlStack


def test_a_position_error_alone_asks_for_no_yaw_rate():
    cfg = load_config()
    hover = load_scenario(DEFAULT_CONFIG.parent / "scenarios" / "hover.toml")  # (0, 0, 5), yaw 0
    stack = ControlStack(ControllerKind.NOMINAL, cfg.vehicle, cfg.controller, hover.reference)
    out = stack.step(0.0, np.array([-2.0, 0.0, 5.0, 0.0]), np.zeros(4))  # 2 m behind in x, on heading
    assert out.mu[0] > 1.0  # it moves towards the reference
    assert abs(out.mu[3]) < 0.02, out.mu  # zero up to the solver's tolerance
