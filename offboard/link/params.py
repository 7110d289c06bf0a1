"""One autopilot parameter read and set over MAVLink, and ArduPilot's GUID_TIMEOUT lowered while we fly.

    value = read_param(session, "GUID_TIMEOUT", timeout_s=1.0)        # PARAM_REQUEST_READ -> PARAM_VALUE
    echo = set_param(session, "GUID_TIMEOUT", 1.0, timeout_s=1.0)     # PARAM_SET -> PARAM_VALUE (the echo)

GUID_TIMEOUT is how long ArduCopter keeps flying the last GUIDED velocity setpoint once the
companion goes silent (3 s by default). `GuidedTimeout.lower()` reads it, sets the vehicle file's
`[safety] guided_timeout_s` and checks the echo; `restore()` sets the original back at exit. A
companion killed outright cannot restore it, and ArduPilot keeps a PARAM_SET across reboots: so the
original is written first to a small state file keyed by the vehicle's link (next to the link locks),
and a later run that finds the lowered value still there restores the original recorded in it, not
the lowered value. The file is removed once the original is back.
PX4's counterpart, COM_OF_LOSS_T, is the user's to set: it is never changed here.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from offboard.link import codec

GUID_TIMEOUT = "GUID_TIMEOUT"
_SAME = 1e-3  # REAL32 parameters round-trip through float32


def _param_id(name: str) -> bytes:
    return name.encode("ascii")[:16]


def _wait_value(session, name: str, timeout_s: float, poll_s: float = 0.02) -> float | None:
    deadline = session.clock.now() + timeout_s
    while session.clock.now() < deadline:
        session.update()
        while session.param_values:
            msg = session.param_values.pop(0)
            pid = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
            if pid.rstrip("\x00") == name:
                return float(msg.param_value)
        session.clock.sleep_until(session.clock.now() + poll_s)
    return None


def read_param(session, name: str, *, timeout_s: float = 1.0, tries: int = 3) -> float | None:
    """The vehicle's value of `name`, or None when it never answered."""
    sysid, compid = session.outbox.target()
    for _ in range(tries):
        session.param_values.clear()
        session.connection.send(codec.mavlink.MAVLink_param_request_read_message(sysid, compid, _param_id(name), -1))
        value = _wait_value(session, name, timeout_s)
        if value is not None:
            return value
    return None


def set_param(session, name: str, value: float, *, timeout_s: float = 1.0, tries: int = 3) -> float | None:
    """Set `name` (REAL32) and return the value the vehicle echoed, or None when it never did."""
    sysid, compid = session.outbox.target()
    echo = None
    for _ in range(tries):
        session.param_values.clear()
        session.connection.send(
            codec.mavlink.MAVLink_param_set_message(
                sysid, compid, _param_id(name), float(value), codec.mavlink.MAV_PARAM_TYPE_REAL32
            )
        )
        echo = _wait_value(session, name, timeout_s)
        if echo is not None and abs(echo - value) < _SAME:
            return echo
    return echo


class GuidedTimeout:
    """GUID_TIMEOUT lowered for the flight and restored after; `report` goes to results.json."""

    def __init__(self, session, wanted_s: float, state_file: Path, *, timeout_s: float = 1.0, log=print):
        self.session = session
        self.wanted_s = float(wanted_s)
        self.state_file = Path(state_file)
        self.timeout_s = timeout_s
        self.log = log
        self.original_s: float | None = None
        self.report: dict = {"param": GUID_TIMEOUT, "wanted_s": self.wanted_s}

    def _recorded(self, now_s: float) -> float | None:
        """The original a run that did not finish recorded, if the vehicle still has its lowered value."""
        try:
            state = json.loads(self.state_file.read_text())
            original, lowered = float(state["original_s"]), float(state["lowered_s"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        if abs(now_s - lowered) >= _SAME:  # changed since (by the user, or restored): not ours any more
            return None
        self.log(
            f"{GUID_TIMEOUT} {now_s:g} s was left lowered by a companion that did not finish "
            f"({state.get('by', '?')}); its original {original:g} s is restored at exit (state {self.state_file})"
        )
        self.report["left_lowered_by"] = state.get("by")
        return original

    def lower(self) -> bool:
        """Read, record, lower and confirm; False (flight goes on, said so) when the vehicle did not answer."""
        now = read_param(self.session, GUID_TIMEOUT, timeout_s=self.timeout_s)
        if now is None:
            self.log(f"{GUID_TIMEOUT}: no PARAM_VALUE answer; left as the vehicle has it")
            self.report["error"] = "no PARAM_VALUE answer to PARAM_REQUEST_READ"
            return False
        recorded = self._recorded(now)
        self.original_s = recorded if recorded is not None else now
        self.report.update(original_s=self.original_s, found_s=now)
        if now <= self.wanted_s + _SAME and recorded is None:
            self.log(f"{GUID_TIMEOUT} {now:g} s: already within {self.wanted_s:g} s ([safety] guided_timeout_s)")
            self.report["set_s"] = now
            self.original_s = None  # nothing to restore
            return True
        self.state_file.parent.mkdir(parents=True, exist_ok=True)
        state = {"original_s": self.original_s, "lowered_s": self.wanted_s, "by": f"offboard run, pid {os.getpid()}"}
        self.state_file.write_text(json.dumps(state) + "\n")
        echo = set_param(self.session, GUID_TIMEOUT, self.wanted_s, timeout_s=self.timeout_s)
        self.report["set_s"] = echo
        if echo is None or abs(echo - self.wanted_s) >= _SAME:
            self.log(f"{GUID_TIMEOUT}: set to {self.wanted_s:g} s not confirmed (echo {echo}); the vehicle keeps it")
            self.report["error"] = f"PARAM_SET not confirmed (echo {echo})"
            return False
        self.log(
            f"{GUID_TIMEOUT} {now:g} s -> {echo:g} s for this flight (the vehicle stops {echo:g} s after our last "
            f"setpoint); {self.original_s:g} s restored at exit"
        )
        return True

    def restore(self) -> None:
        """Set the original back and confirm it; the state file goes once it is back."""
        if self.original_s is None:
            return
        echo = set_param(self.session, GUID_TIMEOUT, self.original_s, timeout_s=self.timeout_s)
        self.report["restored_s"] = echo
        if echo is not None and abs(echo - self.original_s) < _SAME:
            self.log(f"{GUID_TIMEOUT} restored to {echo:g} s")
            self.state_file.unlink(missing_ok=True)
            self.original_s = None
        else:
            self.log(
                f"{GUID_TIMEOUT}: restoring {self.original_s:g} s not confirmed (echo {echo}); "
                f"the next run restores it from {self.state_file}"
            )
