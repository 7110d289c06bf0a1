"""Measure one sitl-plant at 1x: CPU share, stream rates, offboard-loss failsafe delay.

    python -m sitl_plant.bench [--seconds 20] [--instance 190] [--physics rigid-body] [-- extra sitl-plant args]

Starts `sitl-plant` as a child process, flies it with a pymavlink client (arm, OFFBOARD,
BODY_NED climb + forward + yaw rate at 20 Hz, the scenario's disturbance on), and prints
the plant's CPU share (from /proc, Linux), the rates of its streams as received, and the
delay from the last setpoint to the failsafe EVENT and HEARTBEAT. Figures, not assertions.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import socket
import subprocess
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sitl_plant import px4_messages  # noqa: E402


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl_plant.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measurement window (wall s)")
    ap.add_argument("--instance", type=int, default=190)
    ap.add_argument(
        "--physics",
        choices=("model-form", "rigid-body"),
        default="model-form",
        help="sitl-plant --physics (%(default)s)",
    )
    ap.add_argument("extra", nargs="*", help="extra sitl-plant arguments (after --)")
    args = ap.parse_args(argv)
    inst = args.instance
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + inst}", source_system=1, source_component=191)
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl_plant.cli",
            "--instance",
            str(inst),
            "--bind",
            "127.0.0.1",
            "--gcs-target",
            f"127.0.0.1:{_free_udp()}",
            "--physics",
            args.physics,
            *args.extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        if conn.wait_heartbeat(timeout=30) is None:  # the 6-DoF plant imports scipy first
            print("no HEARTBEAT from sitl-plant", file=sys.stderr)
            return 1

        sysid = conn.target_system  # PX4: instance + 1
        px4_messages.register(sys.modules[type(conn.mav).__module__])

        def setpoint():
            conn.mav.set_position_target_local_ned_send(0, sysid, 1, 8, 1479, 0, 0, 0, 0.5, 0, -0.5, 0, 0, 0, 0, 0.2)

        def command(cmd, *p):
            conn.mav.command_long_send(sysid, 1, cmd, 0, *(list(p) + [math.nan] * (7 - len(p))))

        setpoint()
        command(400, 1)
        time.sleep(0.05)
        command(176, 1, 6, 0)
        counts: collections.Counter = collections.Counter()
        t_end = time.monotonic() + 2.0 + args.seconds
        t0 = c0 = None
        next_sp = 0.0
        last_sent = time.monotonic()
        while time.monotonic() < t_end:
            now = time.monotonic()
            if t0 is None and now >= t_end - args.seconds:
                t0, c0 = now, _cpu_s(plant.pid)
                counts.clear()
            if now >= next_sp:
                setpoint()
                last_sent = time.monotonic()
                next_sp = now + 0.05
            msg = conn.recv_match(blocking=True, timeout=0.01)
            if msg is not None:
                counts[msg.get_type()] += 1
        span, cpu = time.monotonic() - t0, _cpu_s(plant.pid) - c0
        print(
            f"sitl-plant CPU share at 1x, {args.physics} physics (flying OFFBOARD, client at 20 Hz): "
            f"{100 * cpu / span:.1f}% of one core over {span:.1f} s (1-min load {os.getloadavg()[0]:.2f})"
        )
        print(
            "stream rates received (Hz): "
            + ", ".join(f"{k} {v / span:.2f}" for k, v in sorted(counts.items()) if v / span >= 0.3)
        )
        t_last = last_sent  # stop streaming: offboard loss
        event_seen = False
        while time.monotonic() < t_last + 5:
            msg = conn.recv_match(type=["HEARTBEAT", "EVENT"], blocking=True, timeout=0.1)
            if msg is not None and msg.get_type() == "EVENT" and not event_seen:
                event_seen = True
                print(f"failsafe EVENT {time.monotonic() - t_last:.3f} s after the last setpoint (the switch)")
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.custom_mode != 6 << 16:
                print(
                    f"failsafe HEARTBEAT {time.monotonic() - t_last:.3f} s after the last setpoint "
                    f"(custom_mode 0x{msg.custom_mode:08x}, system_status {msg.system_status}; the 1 Hz "
                    "heartbeat announces it late, as real PX4)"
                )
                break
        return 0
    finally:
        plant.terminate()
        try:
            plant.wait(5)
        except subprocess.TimeoutExpired:
            plant.kill()
        conn.close()


if __name__ == "__main__":
    sys.exit(main())
