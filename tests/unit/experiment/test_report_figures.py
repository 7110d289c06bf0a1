"""The report's figures say what they show: one legend entry per line and controller (no
"adaptive adaptive"), the truth under each estimator's column, solver time as a distribution
per controller; and the table prints '-' where a short flight has no RMSE after 10 s."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib
import numpy as np

from offboard.experiment.metrics import summarize
from offboard.experiment.report import _plot_disturbance, _plot_solve_time, format_table
from offboard.experiment.trace import Trace

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

NAMES = ("nominal", "adaptive", "mod", "adaptive_mod")


def _trace(name: str, seconds: float = 3.0) -> Trace:
    rng = np.random.default_rng(len(name))
    tr = Trace(name, 1 / 30)
    for k in range(int(seconds * 30)):
        t = k / 30
        d = np.array([1.0, np.sin(t), 0.5, 0.2])
        obs = d * (1 - np.exp(-6 * t)) if "mod" in name else np.zeros(4)
        ada = 0.5 * d if name.startswith("adaptive") else np.zeros(4)
        step = SimpleNamespace(
            eta_ref=np.array([t, 0, 1, 0]),
            mu=np.zeros(4),
            mu_nmpc=np.zeros(4),
            mu_adaptive=np.zeros(4),
            d_hat_observer=obs,
            d_hat_adaptive=ada,
            solve_ms=0.2 + rng.exponential(0.1),
            iterations=1,
            ok=True,
            fallback="none",
        )
        tr.append(t, np.array([t - 0.1, 0, 1, 3.1 * np.sin(5 * t)]), np.zeros(4), step, d, 1.0)
    return tr


def test_disturbance_legends_name_each_controller_once_beside_the_truth():
    traces = {n: _trace(n) for n in NAMES}
    fig = _plot_disturbance(plt, traces, {n: f"C{i}" for i, n in enumerate(NAMES)}, dict.fromkeys(NAMES, "-"))
    (obs_ax, ada_ax) = fig.axes[0], fig.axes[1]  # top row: one column per estimator
    obs = [ln.get_label() for ln in obs_ax.get_lines()]
    ada = [ln.get_label() for ln in ada_ax.get_lines()]
    assert obs == ["applied d (truth)", "mod", "adaptive_mod"]
    assert ada == ["applied d (truth)", "adaptive", "adaptive_mod"]
    assert "observer" in obs_ax.get_title() and "adaptive law" in ada_ax.get_title()
    plt.close(fig)


def test_solve_time_is_a_distribution_per_controller():
    traces = {n: _trace(n) for n in NAMES}
    fig = _plot_solve_time(plt, traces, {n: f"C{i}" for i, n in enumerate(NAMES)})
    box, cdf = fig.axes
    assert [t.get_text() for t in box.get_xticklabels()] == list(NAMES)
    labels = [ln.get_label() for ln in cdf.get_lines()]
    assert len(labels) == 4 and all(lbl.split(":")[0] in NAMES for lbl in labels)
    assert cdf.get_xscale() == "log" and box.get_yscale() == "log"
    plt.close(fig)


def test_a_short_flight_shows_no_nan_in_the_table():
    traces = {n: _trace(n) for n in NAMES}
    table = format_table({n: summarize(tr, (4, 4, 5, 3)) for n, tr in traces.items()})
    assert "nan" not in table and all(f"{n} " in table for n in NAMES)
    assert all(line.split()[2] == "-" for line in table.splitlines()[2:])  # 3 s: no RMSE after 10 s
