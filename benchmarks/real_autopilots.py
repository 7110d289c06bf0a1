"""Flight tables on real autopilots: `offboard run` on PX4 SIH and ArduCopter SITL, one fresh
autopilot per flight, real time. Prints one row per flight and a summary per cell, writes
<out>/table.json; every flight's report (results.json, CSV) stays under <out>/<flight>/.

    OFFBOARD_PX4_SITL=DIR/px4-sih OFFBOARD_ARDUPILOT_SITL=DIR/arducopter-sitl \\
    python benchmarks/real_autopilots.py --out results/real --flights 2 \\
        --cells px4:px4-sih:nominal,mod,adaptive_mod ardupilot:arducopter-sitl:adaptive_mod \\
        --cells ardupilot-wind:arducopter-sitl:adaptive_mod px4:m100:nominal,adaptive_mod

A cell is AUTOPILOT:CONFIG:CONTROLLERS; AUTOPILOT is px4, ardupilot or ardupilot-wind (SIM_WIND_SPD 5,
SIM_WIND_T 1: uniform 5 m/s wind), CONFIG a name in config/vehicles/ or config/ (m100). Columns:
rmse after 10 s, its residual split (mean bias; the part explained by a pure lag behind the
reference, with that lag), the worst axis' share of steps at a bound, limit cycle (metrics' dominant
frequency; the guard's longest cycling stretch), solver failures, loop p99 and the exit code.
`--extra` passes arguments to every `offboard run` (`--arm` is always given: these flights arm the SITL).
`python benchmarks/real_autopilots.py --markdown OUT1/table.json OUT2/table.json ... [--save FILE]` prints the
merged table (docs/autopilots.md section 4); --save writes the merged rows too (docs/results/real/, which the
README's real-autopilot table is generated from by scripts/readme_tables.py).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from offboard.config import load_config
from offboard.ports import instance_ports, port_free

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "config" / "scenarios" / "paper.toml"
WIND = {"SIM_WIND_SPD": 5, "SIM_WIND_T": 1, "SIM_WIND_DIR": 0}


def config_path(name: str) -> Path:
    for p in (REPO / "config" / "vehicles" / f"{name}.toml", REPO / "config" / f"{name}.toml", Path(name)):
        if p.is_file():
            return p
    raise SystemExit(f"no vehicle config {name!r} in config/vehicles/ or config/")


def _script(env: str, name: str) -> Path:
    folder = os.environ.get(env)
    if not folder:
        raise SystemExit(f"{env} is not set: point it at the {name} folder")
    return Path(folder).resolve() / name


def px4_instance(first: int) -> int:
    for inst in range(first, 10):  # PX4 sends to 14549 for every instance above 9
        if all(port_free(p) for p in instance_ports(inst)):
            return inst
    raise SystemExit("no free PX4 instance")


def _script_run(args, env, timeout, out_path=None) -> None:
    """A start/stop script with its output in a file (never a pipe: the autopilot it leaves
    running would hold the pipe open and the call would wait for it)."""
    with out_path.open("w") if out_path else open(os.devnull, "w") as fh:
        subprocess.run(
            args, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, check=True, timeout=timeout
        )


def fly(autopilot: str, config: Path, controller: str, out: Path, args) -> dict:
    """One flight on a freshly started autopilot; -> the row of the table."""
    run_dir = out.parent / "run-dirs" / out.name
    cmd = [
        sys.executable,
        "-m",
        "offboard.cli",
        "run",
        "--arm",
        "--controller",
        controller,
        "--config",
        str(config),
        "--scenario",
        str(args.scenario),
        "--duration",
        str(args.duration),
        "--telemetry",
        "off",
        "--no-figures",
        "--report",
        str(out),
        *args.extra,
    ]
    log = out.with_suffix(".log")
    out.parent.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    if autopilot == "px4":
        script = _script("OFFBOARD_PX4_SITL", "px4-sih")
        inst = px4_instance(args.px4_instance)
        env = dict(os.environ, PX4_INSTANCE=str(inst))
        _script_run([str(script), "start", str(run_dir)], env, 120, out.parent / f"{out.name}.start")
        try:
            with log.open("w") as fh:
                rc = subprocess.run(
                    cmd + ["--instance", str(inst)],
                    stdout=fh,
                    stderr=subprocess.STDOUT,
                    cwd=REPO,
                    timeout=args.duration + 240,
                ).returncode
        finally:
            _script_run([str(script), "stop", str(run_dir)], env, 30)
    else:
        script = _script("OFFBOARD_ARDUPILOT_SITL", "arducopter-sitl")
        params = dict(args.ardupilot_param)
        if autopilot == "ardupilot-wind":
            params.update(WIND)
        parm = out.parent / f"{out.name}.parm"
        parm.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
        inst = args.ardupilot_instance
        # SERIAL0 as a TCP server (5760+10I): the companion may connect after the EKF has settled
        env = dict(os.environ, AP_INSTANCE=str(inst), SERIAL0="tcp:0")
        _script_run([str(script), "start", str(run_dir), "0", str(parm)], env, 30, out.parent / f"{out.name}.start")
        try:
            time.sleep(args.ardupilot_settle)
            for _ in range(8):
                with log.open("w") as fh:
                    rc = subprocess.run(
                        cmd + ["--connect", f"tcp:127.0.0.1:{5760 + 10 * inst}"],
                        stdout=fh,
                        stderr=subprocess.STDOUT,
                        cwd=REPO,
                        timeout=args.duration + 240,
                    ).returncode
                text = log.read_text()
                # no LOCAL_POSITION_NED before the EKF has an origin; "Need Position Estimate": try again
                if not ("refused to arm" in text or "telemetry did not arrive: LOCAL_POSITION_NED" in text):
                    break
                time.sleep(5)
        finally:
            _script_run([str(script), "stop", str(run_dir)], env, 30)
    return row(out, rc, time.monotonic() - started)


def residual(csv_path: Path, mu_max=None) -> dict:
    """What the position error after 10 s is made of, per axis: its mean (bias), the part a pure
    lag behind the reference explains (e ~ lag * d(eta_ref)/dt, least squares) and the rest."""
    with csv_path.open() as fh:
        rows = list(csv.DictReader(r for r in fh if not r.startswith("#")))
    t = np.array([float(r["t"]) for r in rows])
    ref = np.array([[float(r[f"eta_ref_{a}"]) for a in "xyz"] for r in rows])
    eta = np.array([[float(r[f"eta_{a}"]) for a in "xyz"] for r in rows])
    keep = t >= 10.0
    e, ref_dot = (ref - eta)[keep], np.gradient(ref, t, axis=0)[keep]
    # the longest time between two control steps: a starved companion (a loaded host) leaves the
    # autopilot flying its last setpoint meanwhile
    out = {"rmse": [], "bias": [], "lag_s": [], "lag_share": [], "max_gap_s": float(np.max(np.diff(t)))}
    if mu_max is not None:  # after 10 s, as the rmse (the paper's start is 5 m below its reference)
        mu = np.array([[float(r[f"mu_mu_{a}"]) for a in "xyz"] for r in rows])[keep]
        out["at_bound_after_10s"] = float(np.max(np.mean(np.abs(mu) >= np.asarray(mu_max[:3]) * (1 - 1e-6), axis=0)))
    for i in range(3):
        ei = e[:, i] - e[:, i].mean()
        d = ref_dot[:, i] - ref_dot[:, i].mean()
        lag = float(ei @ d / (d @ d)) if d @ d > 0 else 0.0
        rest = ei - lag * d
        total = float(np.mean(e[:, i] ** 2))
        out["rmse"].append(float(np.sqrt(total)))
        out["bias"].append(float(e[:, i].mean()))
        out["lag_s"].append(lag)
        out["lag_share"].append(1 - float(np.mean(rest**2) + e[:, i].mean() ** 2) / total if total > 0 else 0.0)
    return out


def row(out: Path, rc: int, wall_s: float) -> dict:
    res = out / "results.json"
    if not res.is_file():
        return {"flight": out.name, "exit": rc, "wall_s": round(wall_s, 1)}
    data = json.loads(res.read_text())
    name = next(k for k in data if not k.startswith("_"))
    r = data[name]
    chatter = r.get("chatter", {})
    guard = r.get("guard", {})
    mu_max = load_config(data["_meta"]["config"]).controller.mu_max if "config" in data.get("_meta", {}) else None
    resid = (
        residual(out / f"{name}.csv", mu_max) if (out / f"{name}.csv").is_file() and r.get("steps", 0) > 400 else None
    )
    return {
        "flight": out.name,
        "exit": rc,
        "rmse_after_10s_m": r.get("pos_rmse_after_10s_m"),
        "at_bound_max": max(chatter.get("at_bound_fraction", [0.0])[:3]),
        "limit_cycle_hz": chatter.get("limit_cycle_hz"),
        "guard_level": guard.get("level"),
        "guard_longest_cycle_s": guard.get("longest_cycle_s"),
        "guard_events": guard.get("events"),
        "solver_failures": r.get("solver_failures"),
        "loop_p99_ms": r.get("loop_ms", {}).get("p99"),
        "deadline_misses": r.get("deadline_misses"),
        "residual": resid,
        "wall_s": round(wall_s, 1),
    }


def fmt(r: dict) -> str:
    if r.get("rmse_after_10s_m") is None:
        return f"{r['flight']:<44} exit {r['exit']} (no trace)"
    lc = [f"{v:.2f}" for v in (r["limit_cycle_hz"] or []) if v]
    res = r["residual"]
    split = (
        (
            f" bias {np.round(res['bias'], 2).tolist()}"
            f" lag {np.round(np.array(res['lag_s']) * 1e3).astype(int).tolist()}"
            f" ms ({np.round(100 * np.array(res['lag_share'])).astype(int).tolist()} %)"
        )
        if res
        else ""
    )
    return (
        f"{r['flight']:<44} {r['rmse_after_10s_m']:6.3f} m  bound {100 * r['at_bound_max']:4.1f} %  "
        f"cycle {','.join(lc) or '-':<9} guard {r['guard_level'] or '-'}/{r['guard_longest_cycle_s'] or 0:.1f} s  "
        f"fail {r['solver_failures']}  p99 {r['loop_p99_ms']:.1f} ms  exit {r['exit']}{split}"
    )


def markdown(rows: list[dict]) -> str:
    """One line per (autopilot, config, controller): every flight's figures, and the ratio of the
    median rmse to nominal's on the same autopilot and config."""
    cells: dict = {}
    for r in rows:
        cells.setdefault((r["autopilot"], r["config"], r["controller"]), []).append(r)
    nominal = {
        (a, c): np.median(
            [r["rmse_after_10s_m"] for r in rs if r.get("rmse_after_10s_m") is not None and r["exit"] == 0]
        )
        for (a, c, k), rs in cells.items()
        if k == "nominal"
    }
    lines = [
        "| autopilot | config | controller | flights | rmse after 10 s [m] | vs nominal "
        "| at bound, worst axis % (after 10 s) "
        "| limit cycle | guard (longest flagged s) | solver failures | loop p99 [ms] | longest step gap [s] | exit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (ap, cfg, ctl), rs in cells.items():
        ok = [
            r for r in rs if r.get("rmse_after_10s_m") is not None and r["exit"] == 0
        ]  # a cut-short flight: exit only
        rmse = [r["rmse_after_10s_m"] for r in ok]
        ratio = np.median(rmse) / nominal[(ap, cfg)] if ok and (ap, cfg) in nominal else float("nan")
        cyc = sorted({f"{v:.2f} Hz" for r in ok for v in (r["limit_cycle_hz"] or []) if v}) or ["none"]
        guard = ", ".join(f"{r['guard_level']} ({r['guard_longest_cycle_s']:.1f})" for r in ok)
        rmse_s = " / ".join(f"{v:.3f}" for v in rmse)
        bound_s = " / ".join(
            f"{100 * r['at_bound_max']:.1f} ({100 * r['residual'].get('at_bound_after_10s', np.nan):.1f})"
            for r in ok
            if r.get("residual")
        )
        p99_s = " / ".join(f"{r['loop_p99_ms']:.0f}" for r in ok)
        exits = " ".join(str(r["exit"]) for r in rs)
        gap_s = " / ".join(f"{r['residual']['max_gap_s']:.2f}" for r in ok if r.get("residual"))
        lines.append(
            f"| {ap} | {cfg} | {ctl} | {len(rs)} | {rmse_s} | {ratio:.2f} | {bound_s} | {', '.join(cyc)} | "
            f"{guard} | {sum(r['solver_failures'] for r in ok)} | {p99_s} | {gap_s} | {exits} |"
        )
    return "\n".join(lines)


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--markdown":  # --markdown TABLE.json ... [--save FILE]
        argv = sys.argv[2:]
        save = None
        if "--save" in argv:
            k = argv.index("--save")
            save, argv = Path(argv[k + 1]), argv[:k] + argv[k + 2 :]
        rows = []
        for path in map(Path, argv):
            for r in json.loads(path.read_text()):  # re-read each flight's report: the same figures, newest analysis
                flight = path.parent / r["flight"]
                fresh = row(flight, r["exit"], r.get("wall_s", 0.0)) if flight.is_dir() else {}
                rows.append({**r, **fresh})
        print(markdown(rows))
        if save is not None:  # the merged rows, for the README's table (scripts/readme_tables.py, kind `real`)
            slim = [{k: v for k, v in r.items() if k != "guard_events"} for r in rows]
            meta = {
                "command_line": "python benchmarks/real_autopilots.py --out DIR ... (docs/autopilots.md section 4)",
                "flights": len(rows),
            }
            save.write_text(json.dumps({"_meta": meta, "flights": slim}, indent=1, default=float) + "\n")
        return 0
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--cells", nargs="+", action="extend", required=True, metavar="AUTOPILOT:CONFIG:CONTROLLERS")
    p.add_argument("--flights", type=int, default=1, help="flights per controller and cell")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--scenario", type=Path, default=PAPER)
    p.add_argument("--px4-instance", type=int, default=5, help="first PX4 instance to try (default 5)")
    p.add_argument("--ardupilot-instance", type=int, default=6)
    p.add_argument("--ardupilot-settle", type=float, default=30.0, help="wall s before connecting (EKF, GPS)")
    p.add_argument(
        "--ardupilot-param",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        type=lambda s: s.split("=", 1),
        help="extra ArduPilot parameters for every flight",
    )
    p.add_argument("--extra", action="append", default=[], help="one more `offboard run` argument (repeat)")
    args = p.parse_args()
    rows = []
    print(f"load {open('/proc/loadavg').read().split()[0]} at start", flush=True)
    for cell in args.cells:
        autopilot, cfg, controllers = cell.split(":")
        if autopilot not in ("px4", "ardupilot", "ardupilot-wind"):
            raise SystemExit(f"--cells {cell}: autopilot must be px4, ardupilot or ardupilot-wind")
        for controller in controllers.split(","):
            for k in range(args.flights):
                name = f"{autopilot}-{cfg}-{controller}-{k + 1}"
                r = fly(autopilot, config_path(cfg), controller, args.out / name, args)
                r.update(autopilot=autopilot, config=cfg, controller=controller)
                rows.append(r)
                print(fmt(r), flush=True)
    print(f"load {open('/proc/loadavg').read().split()[0]} at end")
    print("\nmedian per cell (rmse after 10 s, m):")
    cells = {}
    for r in rows:
        cells.setdefault((r["autopilot"], r["config"], r["controller"]), []).append(r)
    for (ap, cfg, ctl), rs in cells.items():
        vals = [r["rmse_after_10s_m"] for r in rs if r.get("rmse_after_10s_m") is not None]
        med = f"{np.median(vals):.3f}" if vals else "-"
        print(f"  {ap:<15} {cfg:<16} {ctl:<13} {med:>7}  ({len(vals)} flights, exits {[r['exit'] for r in rs]})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.json").write_text(json.dumps(rows, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
