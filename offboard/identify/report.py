"""What `offboard identify` writes: the vehicle config with xi replaced, the fit report
(JSON + PNG next to it) and the printed table."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from flightspec.autopilot import ResponseSpec
from offboard.identify.core import Identification, Validation
from offboard.identify.regression import ACCEL_UNITS, AXIS_NAMES, COLUMNS, N_XI

ASSUMPTIONS = (
    "input: the command actually sent (mu_mu_* columns), zero-order held from its time stamp "
    "(plus the dead time); output: the measured body velocity nu (nu_* columns)",
    "no disturbance during the flight (d = 0 in eq. 40): wind or a payload push is read as model error",
    "accelerations are never differenced: both sides are filtered with the same zero-phase kernel "
    "and the velocity's derivative is taken through the kernel's derivative",
    "measurement noise is taken as white; its variance (from second differences) is removed from "
    "the normal equations (bias-compensated least squares)",
)


def _finite(v):
    v = float(v)
    return v if np.isfinite(v) else None


def fit_report(ident: Identification, validation: Validation | None, meta: dict) -> dict:
    fit = ident.fit
    params = []
    for col in COLUMNS:
        j = col.index
        rel = abs(fit.std_err[j]) / max(abs(fit.xi[j]), 1e-12) if np.isfinite(fit.std_err[j]) else None
        params.append(
            {
                "name": f"xi{j + 1}",
                "meaning": col.meaning,
                "axis": AXIS_NAMES[col.row],
                "prior": float(fit.prior[j]),
                "identified": float(fit.xi[j]),
                "std_err": _finite(fit.std_err[j]),
                "rel_std_err": _finite(rel) if rel is not None else None,
                "identifiable": bool(fit.identifiable[j]),
                "kept_prior_because": fit.reasons.get(j),
            }
        )
    axes = []
    for a, ax in enumerate(fit.axes):
        axes.append(
            {
                "axis": AXIS_NAMES[a],
                "fitted": [f"xi{j + 1}" for j in ax.fitted],
                "condition": _finite(ax.condition),
                "n_eff": round(ax.n_eff, 1),
                "accel_r2": _finite(ident.quality["r2"][a]),
                "accel_nrmse": _finite(ident.quality["nrmse"][a]),
                "accel_rmse": _finite(ident.quality["rmse"][a]),
                "accel_units": ACCEL_UNITS[a],
                "command_r2": _finite(ax.r2_command),
                "validation_accel_r2": _finite(validation.quality["r2"][a]) if validation else None,
                "validation_accel_nrmse": _finite(validation.quality["nrmse"][a]) if validation else None,
                "fit_dead_time_s": ident.fit_delay_s[a],
                "fit_lag_s": ident.fit_lag_s[a],
                "dead_time_s": ident.timing.delay_s[a],
                "lag_s": ident.timing.lag_s[a],
                "accel_r2_dead_time_only": _finite(ident.timing.r2_no_lag[a]),
                "accel_r2_dead_time_and_lag": _finite(ident.timing.r2_with_lag[a]),
                "noise_std_nu": float(ident.noise_std[a]),
            }
        )
    unident = [f"xi{j + 1}" for j in range(N_XI) if not fit.identifiable[j]]
    log = ident.log
    return {
        "xi": [float(v) for v in fit.xi],
        "parameters": params,
        "axes": axes,
        "condition_number": _finite(fit.condition),
        "not_identifiable": unident,
        "warnings": list(fit.warnings),
        "timing": {
            "estimated": ident.timing.estimated,
            "note": "xi are fitted with the dead time only (the controller's model has no lag); the "
            "lag is the first-order time constant that, with its own dead time, fits best "
            "(taken as the faster of the lag and the vehicle's own time constant); a lag looks much like "
            "a dead time, so their sum is better determined than the split",
        },
        "filter": {
            "kind": "cos^4 kernel, zero phase",
            "cutoff_hz": ident.filter.cutoff_hz,
            "length_s": ident.filter.length_s,
        },
        "log": {
            "source": log.source,
            "dt_s": log.dt_s,
            "samples": log.samples,
            "duration_s": log.duration_s,
            "segments": len(log.segments),
            "fit_samples": ident.signals.n,
            "notes": list(log.notes),
        },
        "validation": None if validation is None else {"source": validation.source, **validation.quality},
        "assumptions": list(ASSUMPTIONS),
        "offset_ab_m": list(fit.offset_ab),
        **meta,
    }


def format_table(report: dict) -> str:
    lines = [f"{'param':<6} {'prior':>9} {'identified':>11} {'std err':>9} {'rel':>6}  note", "-" * 72]
    for p in report["parameters"]:
        se = f"{p['std_err']:.4f}" if p["std_err"] is not None else "-"
        rel = f"{100 * p['rel_std_err']:.1f}%" if p["rel_std_err"] is not None else "-"
        note = "" if p["identifiable"] else "kept prior: " + p["kept_prior_because"]
        lines.append(f"{p['name']:<6} {p['prior']:>9.4f} {p['identified']:>11.4f} {se:>9} {rel:>6}  {note}")
    lines.append("")
    head = f"{'axis':<15} {'R2 fit':>7} {'NRMSE':>6} {'R2 val':>7} {'cond':>7} {'dead[ms]':>8} {'lag[ms]':>8}"
    lines += [head, "-" * len(head)]
    for a in report["axes"]:
        val = f"{a['validation_accel_r2']:.4f}" if a["validation_accel_r2"] is not None else "-"
        r2 = f"{a['accel_r2']:.4f}" if a["accel_r2"] is not None else "-"
        nr = f"{a['accel_nrmse']:.3f}" if a["accel_nrmse"] is not None else "-"
        cond = f"{a['condition']:.1f}" if a["condition"] is not None else "-"
        # the dead time and lag xi was fitted with (what [autopilot_response] gets)
        lines.append(
            f"{a['axis']:<15} {r2:>7} {nr:>6} {val:>7} {cond:>7} {1e3 * a['fit_dead_time_s']:>8.1f} "
            f"{1e3 * a['fit_lag_s']:>8.1f}"
        )
    if report.get("autopilot_response"):
        lines.append("")
        lines.append("[autopilot_response] written:")
        for key, item in report["autopilot_response"].items():
            shown = "[" + ", ".join(f"{v:g}" for v in item["value"]) + "]" if item["value"] is not None else "-"
            where = {
                "log": "from the log",
                "--delay": "from --delay",
                "kept": "kept from the input file",
                "none": "not written",
            }[item["source"]]
            lines.append(f"  {key:<12} {shown:<32} {where}: {item['note']}")
    if report["not_identifiable"]:
        lines.append("")
        lines.append("not identifiable from this log (prior kept): " + ", ".join(report["not_identifiable"]))
    for w in report["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _table_span(text: str, table: str) -> tuple[int, int] | None:
    """(start, end) of the body of [table] (after its header line, up to the next header)."""
    sec = re.search(rf"^[ \t]*\[{re.escape(table)}\][^\n]*$", text, re.M)
    if sec is None:
        return None
    nxt = re.search(r"^\s*\[", text[sec.end() :], re.M)
    return sec.end(), sec.end() + (nxt.start() if nxt else len(text) - sec.end())


def replace_array(
    text: str, key: str, values, comment: str | None = None, per_line: int = 10, table: str = "vehicle"
) -> str:
    """The file's text with [table] key = [...] replaced (comments and layout elsewhere kept);
    the key is added to the table if absent, and the table appended if absent."""
    span = _table_span(text, table)
    if span is None:
        if table == "vehicle":
            raise ValueError("no [vehicle] table")
        text = text.rstrip("\n") + f"\n\n[{table}]"
        span = (len(text), len(text))
    start, end = span
    body = text[start:end]
    m = re.compile(rf"^([ \t]*{re.escape(key)}[ \t]*=[ \t]*)\[", re.M).search(body)
    if m is None:
        if key == "xi":
            raise ValueError("no xi in [vehicle]")
        items = ", ".join(f"{v:.6g}" for v in values)
        note = f"# {comment}\n" if comment else ""
        body = body.rstrip("\n") + f"\n{note}{key} = [{items}]\n" + ("\n" if end < len(text) else "")
        return text[:start] + body + text[end:]
    close = body.index("]", m.end())
    items = [f"{v:.6g}" for v in values]
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    array = "[" + ",\n      ".join(lines) + "]"
    note = f"# {comment}\n" if comment else ""
    new_body = body[: m.start()] + note + m.group(1) + array + body[close + 1 :]
    return text[:start] + new_body + text[end:]


def replace_xi(text: str, xi, comment: str) -> str:
    return replace_array(text, "xi", xi, comment)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def response_written(ident: Identification, prior: ResponseSpec) -> dict:
    """What goes into [autopilot_response], key by key: {"value": [4] or None, "source", "note"}.
    source "log": estimated from this flight; "kept": the input file's; "none": neither (not written)."""
    src = "log" if ident.timing.estimated else "--delay"
    out = {
        "dead_time_s": {
            "value": [round(v, 4) for v in ident.fit_delay_s],
            "source": src,
            "note": "input dead time per axis xi was fitted with",
        },
        "lag_s": {
            "value": [round(v, 4) for v in ident.fit_lag_s],
            "source": src,
            "note": "first-order lag xi was fitted with (0 where a lag did not improve the fit)",
        },
    }
    lim = ident.limits
    file_accel = np.asarray(prior.accel_max, float)
    accel, from_log, missing = [], [], []
    for i in range(4):
        if lim is not None and lim.reached[i]:
            accel.append(round(lim.peak[i], 3))
            from_log.append(AXIS_NAMES[i].split()[0])
        elif np.isfinite(file_accel[i]):
            accel.append(float(file_accel[i]))
        else:
            missing.append(AXIS_NAMES[i].split()[0])
    peaks = ", ".join(f"{p:.2f}" for p in lim.peak) if lim is not None else "-"
    if missing:
        out["accel_max"] = {
            "value": list(file_accel) if np.isfinite(file_accel).all() else None,
            "source": "none",
            "note": f"not reached in this log on {', '.join(missing)} and not in the input file "
            f"(measured peaks {peaks} m/s^2, rad/s^2): not written",
        }
    else:
        out["accel_max"] = {
            "value": accel,
            "source": "log" if from_log else "kept",
            "note": (f"limit reached on {', '.join(from_log)}; " if from_log else "")
            + f"measured peaks {peaks} (m/s^2, rad/s^2)",
        }
    file_jerk = np.asarray(prior.jerk_max, float)
    out["jerk_max"] = {
        "value": list(file_jerk) if np.isfinite(file_jerk).all() else None,
        "source": "kept" if np.isfinite(file_jerk).all() else "none",
        "note": "not estimated (a jerk limit is not observable through the filter)",
    }
    return out


def write_outputs(
    out_path: Path,
    config_text: str,
    ident: Identification,
    validation: Validation | None,
    meta: dict,
    figure: bool = True,
    offset_m=None,
    prior_response: ResponseSpec | None = None,
) -> dict:
    """out_path (config TOML), out_path.with_suffix('.fit.json') and '.fit.png'; offset_m, when
    given, replaces [vehicle] offset_m too (xi identified for other offsets belong with them).
    [autopilot_response] gets the dead time and lag xi was fitted with, and the acceleration
    limits where the log reached them (report["autopilot_response"] says which came from where)."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    report = fit_report(ident, validation, meta)
    comment = (
        f"identified by `offboard identify` from {ident.log.source} "
        f"(not identifiable, kept: {', '.join(report['not_identifiable']) or 'none'})"
    )
    text = replace_xi(config_text, ident.fit.xi, comment)
    if offset_m is not None:
        text = replace_array(text, "offset_m", offset_m)
    response = response_written(ident, prior_response or ResponseSpec())
    report["autopilot_response"] = response
    for key, item in response.items():
        if item["source"] in ("log", "--delay") or (key == "accel_max" and item["source"] == "kept"):
            note = f"{key}: {item['source']} ({item['note']})" if item["source"] != "kept" else None
            text = replace_array(text, key, item["value"], note, table="autopilot_response")
    _atomic_write(out_path, text)
    json_path = out_path.with_suffix(".fit.json")
    report["outputs"] = {"config": str(out_path), "report": str(json_path)}
    if figure:
        png = out_path.with_suffix(".fit.png")
        plot_accelerations(png, ident, validation)
        report["outputs"]["figure"] = str(png)
    _atomic_write(json_path, json.dumps(report, indent=2) + "\n")
    return report


def plot_accelerations(path: Path, ident: Identification, validation: Validation | None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2 if validation is not None else 1
    fig, axes = plt.subplots(4, cols, figsize=(7 * cols, 9), sharex="col", squeeze=False)
    panels = [("fit", ident.signals.t, ident.measured, ident.predicted, ident.quality)]
    if validation is not None:
        panels.append(("validation", validation.t, validation.measured, validation.predicted, validation.quality))
    for c, (name, t, meas, pred, q) in enumerate(panels):
        for i in range(4):
            ax = axes[i, c]
            ax.plot(t, meas[:, i], lw=0.9, label="measured (filtered)")
            ax.plot(t, pred[:, i], lw=0.9, ls="--", label="model from the command")
            ax.set_ylabel(f"{AXIS_NAMES[i].split()[0]} [{ACCEL_UNITS[i]}]")
            ax.set_title(f"{name}: R2 {q['r2'][i]:.3f}, NRMSE {q['nrmse'][i]:.3f}", fontsize=9)
        axes[0, c].legend(fontsize=8, loc="upper right")
        axes[3, c].set_xlabel("t [s]")
    fig.suptitle("accelerations: measured vs predicted by the identified xi", fontsize=10)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)
