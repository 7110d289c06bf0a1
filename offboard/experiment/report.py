"""Writes a report directory: results.json, one CSV per controller, paper-style PNGs.

Used by `offboard experiment` and `offboard run --report`; every file is written to a
temporary name and renamed, so a report is never half-written."""

from __future__ import annotations

import json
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


def format_table(results: dict[str, dict]) -> str:
    """The comparison table printed by `offboard experiment` and quoted in notes."""
    head = (f"{'controller':<13} {'rmse[m]':>8} {'rmse>10s':>9} {'final |e| x/y/z/psi':>27} "
            f"{'solve med/p99 [ms]':>19} {'fail':>5} {'fallbk':>6} {'sat':>5} {'@lim':>5}")
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        if "pos_rmse_m" not in r:
            continue
        fe = "/".join(f"{v:.3f}" for v in r["final_abs_err"])
        sm = r["solve_ms"]
        fb = sum(r.get("solver_fallbacks", {}).values())
        lim = r.get("at_projection_limit_fraction")
        lim_s = "-" if lim is None else f"{lim:.2f}"
        lines.append(f"{name:<13} {r['pos_rmse_m']:>8.3f} {r['pos_rmse_after_10s_m']:>9.3f} {fe:>27} "
                     f"{sm['median']:>8.2f}/{sm['p99']:<8.2f} {r['solver_failures']:>6d} {fb:>6d} "
                     f"{r.get('saturated_fraction', 0.0):>5.2f} {lim_s:>5}")
    lines.append("fallbk: periods on a fallback plan; sat: fraction of periods with a command at mu_max; "
                 "@lim: fraction with an adaptive parameter at its projection bound")
    return "\n".join(lines)


def write_report(out_dir: str | Path, traces: dict[str, Trace], mu_max, meta: dict | None = None,
                 extra: dict[str, dict] | None = None, figures: bool = True) -> dict:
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


def plot_traces(out: Path, traces: dict[str, Trace]) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []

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
        ax.plot(eta[:, 0], eta[:, 1], eta[:, 2], lw=1, label=name)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    save(fig, "path_3d.png")

    for title, key, labels, fname in (("tracking error eta_d - eta", None, AXIS_LABELS, "errors.png"),
                                      ("commands mu", "mu", CMD_LABELS, "commands.png")):
        fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
        for name, tr in traces.items():
            data = tracking_error(tr) if key is None else tr.array(key)
            for i in range(4):
                axes[i].plot(tr.array("t"), data[:, i], lw=1, label=name)
        for i in range(4):
            axes[i].set_ylabel(labels[i])
            axes[i].grid(alpha=0.3)
        axes[0].set_title(title)
        axes[0].legend(fontsize=7, ncol=3)
        axes[-1].set_xlabel("t [s]")
        save(fig, fname)

    estimating = {n: tr for n, tr in traces.items()
                  if np.any(tr.array("d_hat_observer")) or np.any(tr.array("d_hat_adaptive"))}
    if estimating:
        fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
        truth = first.array("d_true")
        for i in range(4):
            if np.isfinite(truth[:, i]).any():
                axes[i].plot(first.array("t"), truth[:, i], "k", lw=2, label="applied d")
        for name, tr in estimating.items():
            for key, style in (("d_hat_observer", "-"), ("d_hat_adaptive", ":")):
                data = tr.array(key)
                if np.any(data):
                    for i in range(4):
                        axes[i].plot(tr.array("t"), data[:, i], style, lw=1, label=f"{name} {key[6:]}")
        for i in range(4):
            axes[i].set_ylabel(CMD_LABELS[i].replace("mu", "d"))
            axes[i].grid(alpha=0.3)
        axes[0].set_title("disturbance estimates vs applied")
        axes[0].legend(fontsize=7, ncol=2)
        axes[-1].set_xlabel("t [s]")
        save(fig, "disturbance_estimates.png")

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for name, tr in traces.items():
        ax.plot(tr.array("t"), tr.array("solve_ms"), lw=0.8, label=name)
    ax.set_xlabel("t [s]"), ax.set_ylabel("solve time [ms]"), ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    save(fig, "solve_time.png")
    return paths
