"""Writes a report directory: results.json, one CSV per controller, paper-style PNGs.

Used by `offboard experiment` and `offboard run --report`; every file is written to a
temporary name and renamed, so a report is never half-written."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from offboard.experiment.metrics import summarize, tracking_error
from offboard.experiment.trace import Trace

AXIS_LABELS = ("x [m]", "y [m]", "z [m]", "psi [rad]")
CMD_LABELS = ("mu_x [m/s]", "mu_y [m/s]", "mu_z [m/s]", "mu_yaw [rad/s]")


def write_json(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n")
    os.replace(tmp, path)


TABLE_LEGEND = (
    "fallbk: periods on a fallback plan; at bound: largest per-axis fraction of periods at mu_max; "
    "sat: fraction with any command at mu_max; @lim: fraction with an adaptive parameter at its "
    "projection bound"
)


def _num(value, width: int, fmt: str = ".3f") -> str:
    """A table cell; '-' where a figure does not exist (e.g. the RMSE after 10 s of a shorter flight)."""
    return f"{value:>{width}{fmt}}" if value is not None and math.isfinite(value) else f"{'-':>{width}}"


def format_table(results: dict[str, dict], timing: bool = True) -> str:
    """The comparison table printed by `offboard experiment`; `timing=False` leaves out the
    solver-time column (machine- and load-dependent), e.g. for the README's tables, which are
    regenerated from committed results (scripts/readme_tables.py)."""
    solve_head = f" {'solve med/p99 [ms]':>19}" if timing else ""
    head = (
        f"{'controller':<13} {'rmse[m]':>8} {'rmse>10s':>9} {'final |e| x/y/z/psi':>27}{solve_head} "
        f"{'fail':>5} {'fallbk':>6} {'at bound':>9} {'sat':>5} {'@lim':>5}"
    )
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        if "pos_rmse_m" not in r:
            continue
        fe = "/".join(f"{v:.3f}" for v in r["final_abs_err"])
        sm = r["solve_ms"]
        solve = f" {sm['median']:>8.2f}/{sm['p99']:<8.2f}" if timing else ""
        bound = max(r["chatter"]["at_bound_fraction"])
        fb = sum(r.get("solver_fallbacks", {}).values())
        lim = r.get("at_projection_limit_fraction")
        lim_s = "-" if lim is None else f"{lim:.2f}"
        lines.append(
            f"{name:<13} {r['pos_rmse_m']:>8.3f} {_num(r['pos_rmse_after_10s_m'], 9)} {fe:>27}{solve} "
            f"{r['solver_failures']:>{6 if timing else 5}d} {fb:>6d} {bound:>9.3f} "
            f"{r.get('saturated_fraction', 0.0):>5.2f} {lim_s:>5}"
        )
    return "\n".join(lines)


def write_report(
    out_dir: str | Path,
    traces: dict[str, Trace],
    mu_max,
    meta: dict | None = None,
    extra: dict[str, dict] | None = None,
    figures: bool = True,
) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, trace in traces.items():
        results[name] = summarize(trace, mu_max)
        if extra and name in extra:
            results[name].update(extra[name])
        trace.write_csv(out / f"{name}.csv")
    doc = dict(results)
    if meta:
        doc["_meta"] = meta
    write_json(out / "results.json", doc)
    if figures and traces:
        plot_traces(out, traces)
    return results


def _colors(names) -> dict[str, str]:
    """One colour per controller, the same in every figure (matplotlib's tab10 cycle)."""
    return {name: f"C{i % 10}" for i, name in enumerate(names)}


STYLES = ("-", "--", "-.", ":")  # lines that coincide stay visible: each controller its own dash


def plot_traces(out: Path, traces: dict[str, Trace]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    color = _colors(traces)
    style = {name: STYLES[i % len(STYLES)] for i, name in enumerate(traces)}

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p.with_suffix(".tmp.png"), dpi=110)
        os.replace(p.with_suffix(".tmp.png"), p)
        plt.close(fig)
        paths.append(p)

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    first = next(iter(traces.values()))
    ref = first.array("eta_ref")
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.5, label="reference")
    for name, tr in traces.items():
        eta = tr.array("eta")
        ax.plot(eta[:, 0], eta[:, 1], eta[:, 2], lw=1, color=color[name], label=name)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    save(fig, "path_3d.png")

    for title, key, labels, fname in (
        ("tracking error eta_d - eta", None, AXIS_LABELS, "errors.png"),
        ("commands mu", "mu", CMD_LABELS, "commands.png"),
    ):
        fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
        for name, tr in traces.items():
            data = tracking_error(tr) if key is None else tr.array(key)
            if key is None:
                data[1:, 3][np.abs(np.diff(data[:, 3])) > np.pi] = np.nan  # no vertical line at a +-pi wrap
            for i in range(4):
                axes[i].plot(tr.array("t"), data[:, i], lw=1, color=color[name], ls=style[name], label=name)
        for i in range(4):
            axes[i].set_ylabel(labels[i])
            axes[i].grid(alpha=0.3)
        axes[0].set_title(title)
        axes[0].legend(fontsize=7, ncol=min(len(traces), 5))
        axes[-1].set_xlabel("t [s]")
        save(fig, fname)

    p = _plot_disturbance(plt, traces, color, style)
    if p is not None:
        save(p, "disturbance_estimates.png")
    save(_plot_solve_time(plt, traces, color), "solve_time.png")
    return paths


ESTIMATORS = (
    ("d_hat_observer", "d_hat of the momentum observer (eq. 36)"),
    ("d_hat_adaptive", "d_hat of the adaptive law (eq. 15)\nin adaptive_mod: what the observer leaves (eq. 38)"),
)


def _plot_disturbance(plt, traces: dict[str, Trace], color, style):
    """Truth against each estimator's d_hat: one column per estimator, so every legend entry
    names one controller once, and the applied d (the plant's truth) under both."""
    columns = [
        (key, title, {n: tr for n, tr in traces.items() if np.any(np.nan_to_num(tr.array(key)))})
        for key, title in ESTIMATORS
    ]
    columns = [c for c in columns if c[2]]
    if not columns:
        return None
    fig, axes = plt.subplots(4, len(columns), figsize=(6 * len(columns), 8), sharex=True, squeeze=False)
    truth_tr = next((tr for tr in traces.values() if np.isfinite(tr.array("d_true")).any()), None)
    for col, (key, title, estimating) in enumerate(columns):
        for i in range(4):
            ax = axes[i, col]
            if truth_tr is not None:
                ax.plot(
                    truth_tr.array("t"),
                    truth_tr.array("d_true")[:, i],
                    color="0.2",
                    lw=2.5,
                    alpha=0.45,
                    label="applied d (truth)",
                )
            for name, tr in estimating.items():
                ax.plot(tr.array("t"), tr.array(key)[:, i], lw=1.1, color=color[name], ls=style[name], label=name)
            ax.set_ylabel(CMD_LABELS[i].replace("mu", "d"))
            ax.grid(alpha=0.3)
        axes[0, col].set_title(title + ("" if truth_tr is not None else " (truth not recorded)"), fontsize=10)
        axes[0, col].legend(fontsize=7, ncol=3)
        axes[-1, col].set_xlabel("t [s]")
    return fig


def _plot_solve_time(plt, traces: dict[str, Trace], color):
    """Solver time as a distribution per controller: box (median, quartiles; whiskers p1-p99)
    and the empirical CDF on a log axis, which shows the tail a time series hides."""
    names = list(traces)
    data = {}
    for n in names:
        v = traces[n].array("solve_ms")
        data[n] = v[np.isfinite(v) & (v > 0)]
    names = [n for n in names if data[n].size]
    fig, (box, cdf) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [1, 1.3]})
    if names:
        parts = box.boxplot([data[n] for n in names], whis=(1, 99), showfliers=False, patch_artist=True)
        for patch, n in zip(parts["boxes"], names):
            patch.set(facecolor=color[n], alpha=0.35)
        box.set_xticks(range(1, len(names) + 1), names, rotation=20, fontsize=8)
        for k, n in enumerate(names, start=1):
            box.annotate(
                f"p99 {np.percentile(data[n], 99):.2f}",
                (k, np.percentile(data[n], 99)),
                textcoords="offset points",
                xytext=(0, 4),
                ha="center",
                fontsize=7,
            )
        box.set_yscale("log")
        box.set_ylim(top=box.get_ylim()[1] * 2)  # room for the p99 labels
        for n in names:
            v = np.sort(data[n])
            cdf.step(
                v,
                np.arange(1, v.size + 1) / v.size,
                where="post",
                color=color[n],
                label=f"{n}: median {np.median(v):.2f}, max {v[-1]:.2f}",
            )
        cdf.set_xscale("log")
        cdf.legend(fontsize=7, loc="lower right")
    box.set_ylabel("solve time per step [ms]")
    box.set_title("median, quartiles, whiskers p1-p99", fontsize=9)
    box.grid(alpha=0.3, axis="y")
    cdf.set_xlabel("solve time per step [ms]"), cdf.set_ylabel("fraction of steps <= x")
    cdf.set_title("empirical CDF", fontsize=9)
    cdf.grid(alpha=0.3, which="both")
    return fig
