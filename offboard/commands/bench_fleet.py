"""`offboard bench --fleet N`: N `sitl-plant` + `offboard run` pairs on this machine, real UDP.

Each pair gets its own PX4 instance number (ports 14540+I, 14580+I, 18570+I, checked free),
flies the paper scenario at 30 Hz for --fleet-duration seconds and writes its own
`--report` results.json; the figures per pair (deadline misses, loop p99, telemetry age
p99) come from there. CPU time is each process's utime + stime from /proc, in total and as
its share of a core while flying (the last half of the flight, start-up left out: what one
more pair costs); peak memory is its VmHWM (peak resident set), sampled until it exits.
No ground station listens in a fleet, so each plant runs without its GCS link (`--no-gcs`)
unless --fleet-gcs asks for it.

Beside the pairs runs a bare 30 Hz timer (offboard/commands/wake_probe.py), counted over the same
window as the flights, under --realtime one SCHED_FIFO priority above the controllers: no pair can
delay it, so its misses are what the machine itself took (the hypervisor, other sessions' kernel
work), the baseline a pair's misses are read against; a pair's misses above it are the fleet's.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from offboard.commands.wake_probe import summarize
from offboard.ports import free_instances, free_port

CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass
class Proc:
    kind: str  # "sitl-plant" or "offboard run"
    instance: int
    popen: subprocess.Popen
    log: Path
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0
    samples: list = field(default_factory=list)

    def sample(self) -> None:
        pid = self.popen.pid
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            self.cpu_s = (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime
            self.samples.append((time.monotonic(), self.cpu_s))
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    self.peak_rss_mb = max(self.peak_rss_mb, int(line.split()[1]) / 1024.0)
        except (OSError, ValueError, IndexError):
            pass  # exited between samples: keep the last values

    def steady_share(self, t_from: float, t_to: float) -> float | None:
        """CPU share of one core between two instants (monotonic s), from the samples around them:
        the flying part of the run, without the start-up (imports, solver build, take-off)."""
        inside = [(t, c) for t, c in self.samples if t_from <= t <= t_to]
        if len(inside) < 2 or inside[-1][0] - inside[0][0] < 1.0:
            return None
        return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def machine_cpu_ticks() -> dict[str, int] | None:
    """The machine's CPU time by kind since boot (/proc/stat, Linux; clock ticks), or None."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    except OSError:
        return None
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    return dict(zip(names, map(int, fields)))


def machine_shares(before: dict | None, after: dict | None) -> dict | None:
    """Idle and steal (time the hypervisor gave another guest) as % of the machine between two samples."""
    if not before or not after:
        return None
    total = sum(after.values()) - sum(before.values())
    if total <= 0:
        return None
    return {k: round(100.0 * (after[k] - before[k]) / total, 1) for k in ("idle", "steal")}


def limit_verdict(res: dict) -> str:
    """Which resource ran out, from the machine's idle share and the pairs' telemetry ages."""
    machine = res.get("machine_pct")
    ages = [r.get("telemetry_age_p99_ms") for r in res["pairs"] if r.get("telemetry_age_p99_ms") is not None]
    lost = sum(1 for r in res["pairs"] if "error" in r or r.get("stop_reason") != "completed")
    if machine is None:
        return "limit: unknown (no /proc/stat)"
    cpu_bound = machine["idle"] < 5.0
    starved = bool(ages) and max(ages) > 250.0  # several periods old: a plant was not run in time
    what = "CPU: the machine had no idle time left" if cpu_bound else "not CPU: the machine had idle time left"
    misses = sorted(r["deadline_miss_pct"] for r in res["pairs"] if r.get("deadline_miss_pct") is not None)
    host = res.get("host_baseline") or {}
    versus = ""
    if misses and host.get("miss_pct") is not None:
        versus = (
            f"; misses per pair median {misses[len(misses) // 2]:.2f} % against the bare timer's "
            f"{host['miss_pct']:.2f} %"
        )
    return (
        f"limit: {what} (idle {machine['idle']:.1f} %, steal {machine['steal']:.1f} % over the run; "
        f"telemetry age p99 up to {max(ages) if ages else float('nan'):.0f} ms"
        f"{', plants starved' if starved else ''}; {lost} of {len(res['pairs'])} pairs did not complete{versus})"
    )


def _exe(name: str) -> list[str]:
    here = Path(sys.executable).parent / name
    if here.exists():
        return [str(here)]
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"{name} not found (install the package: pip install -e .)")
    return [found]


def run_fleet(
    count: int,
    duration_s: float,
    controller: str,
    solver: str | None,
    realtime: int | None,
    workdir: Path,
    scenario: Path | None = None,
    config: Path | None = None,
    quiet_streams: bool = False,
    no_gcs: bool = True,
) -> dict:
    load_at_start = round(os.getloadavg()[0], 2)
    ticks_at_start = machine_cpu_ticks()
    instances = free_instances(count)
    procs: list[Proc] = []
    env = dict(os.environ, MAVLINK20="1")
    common = (["--config", str(config)] if config else []) + (["--scenario", str(scenario)] if scenario else [])
    started = time.perf_counter()
    probe_json = workdir / "wake-probe.json"
    # one priority above the controllers: no pair can delay it, so what it misses the machine took
    sched = ["--realtime", str(realtime + 1)] if realtime is not None else []
    probe = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "offboard.commands.wake_probe",
            "--duration",
            "100000",
            "--json",
            str(probe_json),
            *sched,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        for inst in instances:
            log = workdir / f"plant-{inst}.log"
            cmd = _exe("sitl-plant") + [
                "--instance",
                str(inst),
                "--bind",
                "127.0.0.1",
                "--tcp-port",
                "0",
                *(["--no-gcs"] if no_gcs else ["--gcs-target", f"127.0.0.1:{free_port()}"]),
                *common,
            ]
            procs.append(
                Proc(
                    "sitl-plant",
                    inst,
                    subprocess.Popen(
                        cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env, start_new_session=True
                    ),
                    log,
                )
            )
        for inst in instances:
            log = workdir / f"run-{inst}.log"
            cmd = _exe("offboard") + [
                "run",
                "--arm",
                "--instance",
                str(inst),
                "--duration",
                str(duration_s),
                "--controller",
                controller,
                "--telemetry",
                "off",
                "--no-figures",
                "--report",
                str(workdir / f"report-{inst}"),
                "--force",
                *common,
            ]
            if solver:
                cmd += ["--solver", solver]
            if realtime is not None:
                cmd += ["--realtime", str(realtime)]
            if quiet_streams:
                cmd += ["--quiet-streams"]
            procs.append(
                Proc(
                    "offboard run",
                    inst,
                    subprocess.Popen(
                        cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env, start_new_session=True
                    ),
                    log,
                )
            )
        runs = [p for p in procs if p.kind == "offboard run"]
        deadline = time.monotonic() + duration_s + 180.0  # take-off, approach and a cold compile
        while any(p.popen.poll() is None for p in runs) and time.monotonic() < deadline:
            for p in procs:
                if p.popen.poll() is None:
                    p.sample()
            time.sleep(0.5)
    finally:
        probe.send_signal(signal.SIGINT)
        for p in procs:
            if p.popen.poll() is None:
                p.sample()
                p.popen.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.popen.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.popen.kill()
                p.popen.wait()
    try:
        probe.wait(timeout=10)
    except subprocess.TimeoutExpired:
        probe.kill()
    wall_s = time.perf_counter() - started
    machine = machine_shares(ticks_at_start, machine_cpu_ticks())
    # steady state: the last duration_s / 2 before the first run ended (every pair is tracking then)
    ends = [p.samples[-1][0] for p in procs if p.kind == "offboard run" and p.samples]
    window = (min(ends) - duration_s / 2, min(ends) - 0.5) if ends else (0.0, 0.0)
    pairs = []
    for inst in instances:
        run = next(p for p in procs if p.kind == "offboard run" and p.instance == inst)
        pairs.append(_pair_row(inst, workdir / f"report-{inst}" / "results.json", run))
    kinds = {}
    for kind in ("offboard run", "sitl-plant"):
        group = [p for p in procs if p.kind == kind]
        shares = [x for x in (p.steady_share(*window) for p in group) if x is not None]
        kinds[kind] = {
            "count": len(group),
            "cpu_s": round(sum(p.cpu_s for p in group), 2),
            "steady_core_share_each_mean": round(sum(shares) / len(shares), 4) if shares else None,
            "steady_core_share_sum": round(sum(shares), 3) if shares else None,
            "peak_rss_mb_max": round(max(p.peak_rss_mb for p in group), 1),
            "peak_rss_mb_each": [round(p.peak_rss_mb, 1) for p in group],
        }
    total_cpu = sum(k["cpu_s"] for k in kinds.values())
    host = _probe_baseline(probe_json, min(ends) - duration_s if ends else 0.0, min(ends) if ends else 0.0)
    return {
        "host_baseline": host,
        "pairs": pairs,
        "processes": kinds,
        "wall_s": round(wall_s, 1),
        "duration_s": duration_s,
        "total_cpu_s": round(total_cpu, 2),
        "cpu_cores_busy": round(total_cpu / wall_s, 3),
        "count": count,
        "controller": controller,
        "solver": solver or "config default",
        "realtime": realtime,
        "quiet_streams": quiet_streams,
        "gcs_link": not no_gcs,
        "cpus": os.cpu_count(),
        "load_avg_1m_at_start": load_at_start,
        "machine_pct": machine,
    }


def _probe_baseline(path: Path, t_from: float, t_to: float) -> dict | None:
    """The bare timer's misses over the flights' window (all pairs tracking), or None if it wrote nothing."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return dict(summarize(data["wakes"], t_from, t_to), sched=data.get("sched"))


def _pair_row(inst: int, results_json: Path, run: Proc) -> dict:
    row = {"instance": inst, "exit_code": run.popen.returncode, "log": str(run.log)}
    try:
        results = json.loads(results_json.read_text())
    except (OSError, ValueError) as exc:
        row["error"] = f"no report ({exc})"
        return row
    name = next(k for k in results if not k.startswith("_"))
    r = results[name]
    steps = r.get("track_steps") or r.get("steps") or 0
    misses = r.get("deadline_misses")
    row.update(
        {
            "track_steps": steps,
            "deadline_misses": misses,
            "deadline_miss_pct": (100.0 * misses / steps) if steps and misses is not None else None,
            "loop_p99_ms": (r.get("loop_ms") or {}).get("p99"),
            "telemetry_age_p99_ms": (r.get("telemetry_age_ms") or {}).get("p99"),
            "solve_median_ms": (r.get("solve_ms") or {}).get("median"),
            "pos_rmse_m": r.get("pos_rmse_m"),
            "stop_reason": r.get("stop_reason"),
        }
    )
    return row


def format_fleet(res: dict) -> str:
    lines = [
        (
            f"{'inst':>5} {'steps':>6} {'misses':>7} {'miss %':>7} {'loop p99 ms':>12} {'tel age p99 ms':>15} "
            f"{'solve med':>9} {'rmse m':>7}  stop"
        )
    ]
    for r in res["pairs"]:
        if "error" in r:
            lines.append(f"{r['instance']:>5}  {r['error']} (exit {r['exit_code']}, log {r['log']})")
            continue

        def f(v, fmt):
            return format(v, fmt) if isinstance(v, (int, float)) else "-"

        lines.append(
            f"{r['instance']:>5} {f(r['track_steps'], '>6d')} {f(r['deadline_misses'], '>7d')} "
            f"{f(r['deadline_miss_pct'], '>7.2f')} {f(r['loop_p99_ms'], '>12.2f')} "
            f"{f(r['telemetry_age_p99_ms'], '>15.1f')} {f(r['solve_median_ms'], '>9.3f')} "
            f"{f(r['pos_rmse_m'], '>7.3f')}  {r.get('stop_reason')}"
        )
    for kind, k in res["processes"].items():
        steady = (
            f", flying {100 * k['steady_core_share_each_mean']:.1f} % of a core each"
            if k.get("steady_core_share_each_mean") is not None
            else ""
        )
        lines.append(
            f"{kind}: {k['count']} processes, CPU {k['cpu_s']:.1f} s{steady}, "
            f"peak RSS max {k['peak_rss_mb_max']:.1f} MB"
        )
    lines.append(
        f"total CPU {res['total_cpu_s']:.1f} s over {res['wall_s']:.1f} s wall = "
        f"{res['cpu_cores_busy']:.2f} of {res['cpus']} cores (1-min load at the start "
        f"{res.get('load_avg_1m_at_start')})"
    )
    host = res.get("host_baseline")
    if host and host.get("periods"):
        lines.append(
            f"host baseline (a bare 30 Hz timer beside the pairs, {host['sched']}, the flights' last "
            f"{res['duration_s']:.0f} s): {host['misses']} misses of {host['periods']} "
            f"({host['miss_pct']:.2f} %), wake-up late p99 {host['late_ms']['p99']:.2f} ms, "
            f"max {host['late_ms']['max']:.1f} ms"
        )
    lines.append(limit_verdict(res))
    return "\n".join(lines)


def run_fleet_command(args: argparse.Namespace) -> int:
    from flightspec import SpecError

    if args.fleet < 1:
        raise SpecError("--fleet: must be >= 1")
    workdir = Path(args.fleet_dir) if args.fleet_dir else Path(tempfile.mkdtemp(prefix="offboard-fleet-"))
    workdir.mkdir(parents=True, exist_ok=True)
    solver = getattr(args, "fleet_solver", None)
    print(
        f"fleet: {args.fleet} x (sitl-plant + offboard run), {args.fleet_duration:.0f} s each, "
        f"controller {args.controller}, solver {solver or 'config default'}, logs in {workdir}",
        flush=True,
    )
    res = run_fleet(
        args.fleet,
        args.fleet_duration,
        args.controller,
        solver,
        args.realtime,
        workdir,
        scenario=args.scenario,
        config=args.config,
        quiet_streams=bool(getattr(args, "fleet_quiet_streams", False)),
        no_gcs=not getattr(args, "fleet_gcs", False),
    )
    print(format_fleet(res))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
        print(f"json: {args.json}")
    return 0 if all("error" not in r for r in res["pairs"]) else 1
