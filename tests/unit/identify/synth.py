"""Open-loop synthetic flights for identification tests: a multisine command straight into
the eq. (40) plant (no controller, so they take milliseconds), optionally delayed and lagged."""

from __future__ import annotations

import numpy as np

from offboard.identify import flight_log
from offboard.model import DisturbedPlant

FREQS = ((0.3, 1.1, 2.4, 3.9), (0.5, 1.4, 2.7, 4.3), (0.7, 1.7, 3.0, 4.7), (0.9, 2.0, 3.5, 5.1))


def synthetic_log(
    xi,
    *,
    delay_fine_steps: int = 0,
    lag_s: float = 0.0,
    duration_s: float = 40.0,
    dt: float = 1 / 30,
    fine: int = 10,
    amplitude=(0.4, 0.4, 0.4, 0.4),
    offset_ab=(0.0, 0.0),
    seed: int = 0,
):
    """Command held over each period of dt; the plant sees it `delay_fine_steps` x dt/fine later,
    through a first-order lag lag_s (integrated at dt/fine)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, dt)
    mu = np.zeros((len(t), 4))
    for i, freqs in enumerate(FREQS):
        for w in freqs:
            mu[:, i] += amplitude[i] * np.sin(w * t + rng.uniform(0, 2 * np.pi))
    plant = DisturbedPlant(xi, offset_ab)
    x = np.zeros(8)
    x[2] = 5.0
    h = dt / fine
    pipe = [np.zeros(4)] * delay_fine_steps
    applied = np.zeros(4)
    eta, nu = np.zeros((len(t), 4)), np.zeros((len(t), 4))
    zero = lambda _t: np.zeros(4)  # noqa: E731
    for k in range(len(t)):
        eta[k], nu[k] = x[:4], x[4:]
        for _ in range(fine):
            pipe.append(mu[k])
            u = pipe.pop(0)
            applied = u if lag_s <= 0 else applied + (1 - np.exp(-h / lag_s)) * (u - applied)
            x = plant.step(x, applied, 0.0, h, zero, 1)
    eta[:, 3] = np.angle(np.exp(1j * eta[:, 3]))
    return flight_log("synthetic", t, eta, nu, mu)
