"""Chatter metrics: a bang-bang limit cycle is found at its frequency; a smooth command is not."""

import numpy as np

from offboard.experiment.metrics import chatter, percentiles

DT = 1 / 30


def test_limit_cycle_between_bounds_is_detected_at_its_frequency():
    t = np.arange(0, 60, DT)
    mu = np.zeros((t.size, 4))
    mu[:, 0] = 4.0 * np.sign(np.sin(2 * np.pi * 0.4 * t))      # 0.4 Hz, at the bound
    mu[:, 1] = 0.5 * np.sin(0.12 * t)                             # the reference's own pace
    out = chatter(mu, (4, 4, 5, 3), DT)
    assert out["at_bound_fraction"][0] > 0.95 and out["at_bound_fraction"][1] == 0
    assert abs(out["limit_cycle_hz"][0] - 0.4) < 0.02
    assert out["limit_cycle_hz"][1] is None and out["limit_cycle_hz"][2] is None
    assert out["rms_step_change"][0] > 1.0 > out["rms_step_change"][1]


def test_percentiles_ignore_non_finite():
    p = percentiles([1.0, 2.0, np.nan, 3.0])
    assert p["median"] == 2.0 and p["max"] == 3.0
