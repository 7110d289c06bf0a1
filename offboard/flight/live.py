"""The live side of TRACK (`offboard run --live`): commands in, the one reference moved, state out.

    LiveControl(reference, inbox, limits, settings, log, speed_m_s, validate=None)
      .begin(t_s)                  live from now: holding where the reference is, the sender's clock started
      .period(t_s, eta_enu) -> bool  one period: drain, check, apply, ack, time out, publish; True: land
      .refuse_pending(why)         before the vehicle is live, or after: every command refused (not_flying)
      .summary() -> dict           the report's `live` block

The control stack is built once on `reference.reference` and never reset between inputs: only the
reference moves, and it moves C2-continuously (offboard/live/reference.py), so the estimators carry
from one goal to the next. Commands are in the autopilot's local NED; the reference works in ENU
and the conversion happens here, once. Every command is checked before it touches the reference
(offboard.live.commands.validate, then vehicle id, finite, inside the geofence, above the floor,
within the limits here again): nothing the safety monitor would refuse becomes a reference. The
state goes to the inbox and to every other output in `state_outputs` (the ROS 2 topic). Times are
scenario seconds (t = 0 when the vehicle went live).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from offboard.frames import yaw_ned_to_enu_rad
from offboard.live.commands import Ack, Goal, Hold, Land, LiveState, Refusal, Trajectory

KINDS = {Goal: "goal", Trajectory: "trajectory", Hold: "hold", Land: "land"}


@dataclass(frozen=True)
class LiveSettings:
    vehicle_id: str = "1"
    timeout_s: float | None = None  # --live-timeout: silence this long -> hold
    tolerance_m: float = 0.1  # within this of the goal, the reference at rest: arrived
    state_rate_hz: float = 4.0  # the state is published this often, and on every change
    settle_s: float = 3.0  # after an arrival, the hold error is measured this long


@dataclass(frozen=True)
class CheckLimits:
    """What the safety monitor allows, as the command check needs it (SafetyLimits' part)."""

    min_altitude_m: float = 0.5
    geofence: object | None = None  # flightspec.vehicle.Geofence


def goal_eta_enu(goal: Goal) -> np.ndarray:
    """Local NED goal -> [x_east_m, y_north_m, z_up_m, psi_enu_rad]; psi NaN keeps the heading."""
    yaw = math.nan if goal.yaw_ned_rad is None else yaw_ned_to_enu_rad(goal.yaw_ned_rad)
    return np.array([goal.east_m, goal.north_m, -goal.down_m, yaw], float)


def point_eta_enu(p) -> np.ndarray:
    yaw = math.nan if p.yaw_ned_rad is None else yaw_ned_to_enu_rad(p.yaw_ned_rad)
    return np.array([p.east_m, p.north_m, -p.down_m, yaw], float)


def _finite(*values) -> bool:
    return all(v is None or math.isfinite(float(v)) for v in values)


class LiveControl:
    def __init__(
        self, reference, inbox, limits: CheckLimits, settings: LiveSettings, log, speed_m_s: float, validate=None
    ):
        """validate(cmd) -> Refusal | None: the way in's own check, run before this one's."""
        self.ref = reference
        self.inbox = inbox
        self.validate = validate
        self.state_outputs = [inbox]
        self.limits = limits
        self.s = settings
        self.log = log
        self.speed_m_s = float(speed_m_s)  # the vehicle's horizontal speed limit (trajectories are held to it)
        self.accepted: Counter = Counter()
        self.refused: Counter = Counter()  # by refusal kind
        self.refused_by_command: Counter = Counter()
        self.arrivals: list[dict] = []
        self.timeouts: list[dict] = []
        self.switches: list[dict] = []  # each input's start: the reference's jump in eta, eta', eta''
        self._was_moving = False
        self.state = LiveState.HOLDING
        self._goal: dict | None = None  # the input being flown, until it is arrived or replaced
        self._settling: dict | None = None  # the last arrival, its hold error being measured
        self._last_command_s = 0.0
        self._timed_out = False
        self._next_publish_s = 0.0
        self._t0_s: float | None = None
        self._seq: int | None = None  # the last accepted command's, repeated in every state
        self._distance_m: float | None = None  # the vehicle from the reference's target, last period

    # -- the flight's side --
    def begin(self, t_s: float) -> None:
        self._t0_s = t_s
        self._last_command_s = t_s
        target = np.asarray(self.ref.target_eta_enu(), float)
        self.log(f"live: holding at {np.round(target[:3], 2).tolist()} (ENU); flying what arrives")
        self._publish(t_s, LiveState.HOLDING, why="live")

    def refuse_pending(self, why: str = "the vehicle is not live") -> None:
        for item in self.inbox.poll():
            if isinstance(item, Refusal):
                self.refused[item.kind] += 1
                continue
            self._refuse(item, Refusal("not_flying", why))

    def period(self, t_s: float, eta_enu) -> bool:
        """-> True when a land request arrived (the flight then ends in the landing hand-back)."""
        land = False
        for item in self.inbox.poll():
            if land and not isinstance(item, Refusal):
                self._refuse(item, Refusal("not_flying", "a land request came first"))
            else:
                land = self._handle(t_s, item) or land
        if land:
            self._publish(t_s, LiveState.LANDING, why="land")
            return True
        if self.s.timeout_s is not None and not self._timed_out and t_s - self._last_command_s >= self.s.timeout_s:
            self._timed_out = True
            self._settled()
            stop_s = self.ref.hold(t_s)
            self._goal = None
            self.timeouts.append({"t_s": round(t_s, 3), "silent_s": round(t_s - self._last_command_s, 3)})
            self.log(f"live: no command for {self.s.timeout_s:g} s; holding (at rest by t = {stop_s:.2f} s)")
            self._publish(t_s, LiveState.HOLDING, why="timeout")
        self._track(t_s, np.asarray(eta_enu, float))
        return False

    def summary(self) -> dict:
        inbox = getattr(self.inbox, "summary", None)
        return {
            "inbox": inbox() if inbox is not None else None,
            "accepted": dict(self.accepted),
            "refused": dict(self.refused),
            "refused_by_command": dict(self.refused_by_command),
            "arrivals": self.arrivals,
            "timeouts": self.timeouts,
            "switches": self.switches,
            "state": self.state.value,
        }

    # -- commands --
    def _handle(self, t_s: float, item) -> bool:
        if isinstance(item, Refusal):  # refused on the way in (malformed, ...): acked there, counted here
            self.refused[item.kind] += 1
            return False
        refusal = self.validate(item) if self.validate is not None else None
        refusal = refusal or self._check(t_s, item)
        if refusal is not None:
            self._refuse(item, refusal)
            return False
        kind = KINDS[type(item)]
        if not isinstance(item, Land):
            try:
                self._apply(t_s, item)
            except ValueError as exc:  # the reference's own refusal (TooFast is one): it changed nothing
                self._refuse(item, Refusal("too_fast", str(exc)))
                return False
        self._last_command_s = t_s
        self._timed_out = False
        self._seq = item.seq
        self.accepted[kind] += 1
        self.inbox.ack(Ack(item.vehicle_id, item.seq, True, kind))
        if isinstance(item, Land):
            self.log(f"live: land requested (seq {item.seq})")
            return True
        return False

    def _refuse(self, cmd, refusal: Refusal) -> None:
        kind = KINDS.get(type(cmd), "malformed")
        self.refused[refusal.kind] += 1
        self.refused_by_command[kind] += 1
        self.log(f"live: refused {kind} seq {getattr(cmd, 'seq', '?')}: {refusal.kind}: {refusal.reason}")
        self.inbox.ack(Ack(getattr(cmd, "vehicle_id", ""), getattr(cmd, "seq", -1), False, kind, refusal))

    def _check(self, t_s: float, cmd) -> Refusal | None:
        if cmd.vehicle_id != self.s.vehicle_id:
            return Refusal("wrong_vehicle", f"for vehicle {cmd.vehicle_id!r}; this is {self.s.vehicle_id!r}")
        if isinstance(cmd, Goal):
            if not _finite(cmd.north_m, cmd.east_m, cmd.down_m, cmd.yaw_ned_rad, cmd.speed_m_s):
                return Refusal("non_finite", "a NaN or infinite value")
            if cmd.speed_m_s is not None and cmd.speed_m_s <= 0:
                return Refusal("malformed", f"speed {cmd.speed_m_s:g} m/s: must be positive")
            target = goal_eta_enu(cmd)
            where = self._check_point(target)
            if where is not None:
                return where
            why = self.ref.check(t_s, target, cmd.speed_m_s)
            return None if why is None else Refusal("too_fast", why)
        if isinstance(cmd, Trajectory):
            return self._check_trajectory(t_s, cmd)
        return None

    def _check_point(self, eta_enu) -> Refusal | None:
        lim = self.limits
        if eta_enu[2] < lim.min_altitude_m:
            return Refusal("min_altitude", f"{eta_enu[2]:g} m up is below the floor {lim.min_altitude_m:g} m")
        if lim.geofence is not None and not lim.geofence.contains(eta_enu[:3]):
            return Refusal("geofence", f"ENU {np.round(eta_enu[:3], 2).tolist()} is outside {lim.geofence.describe()}")
        return None

    def _check_trajectory(self, t_s: float, cmd: Trajectory) -> Refusal | None:
        pts = cmd.points
        if len(pts) < 2:
            return Refusal("malformed", "a trajectory needs at least two points")
        if not all(_finite(p.t_s, p.north_m, p.east_m, p.down_m, p.yaw_ned_rad) for p in pts):
            return Refusal("non_finite", "a NaN or infinite value")
        times = np.array([p.t_s for p in pts], float)
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            return Refusal("malformed", "point times must start at 0 and increase")
        etas = np.array([point_eta_enu(p) for p in pts])
        for eta in etas:
            where = self._check_point(eta)
            if where is not None:
                return where
        speeds = np.linalg.norm(np.diff(etas[:, :2], axis=0), axis=1) / np.diff(times)
        if speeds.max() > self.speed_m_s:
            return Refusal("too_fast", f"{speeds.max():.2f} m/s between points; the limit is {self.speed_m_s:g} m/s")
        check = getattr(self.ref, "check_follow", None)
        why = check(t_s, times, etas) if check is not None else None
        return None if why is None else Refusal("too_fast", why)

    def _apply(self, t_s: float, cmd) -> None:
        self._settled()
        before = self._sample(t_s)
        self._change(t_s, cmd)
        after = self._sample(t_s)
        if before is not None and after is not None:  # C2: the new input starts from the reference's state
            jumps = [float(np.abs(np.asarray(b)[:3] - np.asarray(a)[:3]).max()) for b, a in zip(before, after)]
            self.switches.append(
                {"t_s": round(t_s, 3), "seq": cmd.seq, "kind": KINDS[type(cmd)], "moving": self._was_moving}
                | dict(zip(("jump_m", "jump_m_s", "jump_m_s2"), (float(f"{j:.3g}") for j in jumps)))
            )

    def _sample(self, t_s: float):
        reference = getattr(self.ref, "reference", None)
        if reference is None:
            return None
        r = reference.sample(t_s)
        self._was_moving = bool(self.ref.moving(t_s))
        return r.eta, r.eta_dot, r.eta_ddot

    def _change(self, t_s: float, cmd) -> None:
        if isinstance(cmd, Goal):
            target = goal_eta_enu(cmd)
            end_s = self.ref.goto(t_s, target, cmd.speed_m_s)
            self._start(t_s, cmd.seq, "goal", target, end_s)
        elif isinstance(cmd, Trajectory):
            etas = np.array([point_eta_enu(p) for p in cmd.points])
            end_s = self.ref.follow(t_s, np.array([p.t_s for p in cmd.points], float), etas)
            self._start(t_s, cmd.seq, "trajectory", etas[-1], end_s)
        else:  # Hold
            stop_s = self.ref.hold(t_s)
            self._goal = None
            self.log(f"live: hold (seq {cmd.seq}), at rest by t = {stop_s:.2f} s")
            self._publish(t_s, LiveState.HOLDING, why="hold", seq=cmd.seq)

    def _start(self, t_s, seq, kind, target_enu, end_s) -> None:
        if self._goal is not None:
            self.log(f"live: {self._goal['kind']} seq {self._goal['seq']} replaced")
        self._goal = {"seq": seq, "kind": kind, "t_command_s": t_s, "end_s": float(end_s), "target": target_enu}
        self.log(
            f"live: {kind} seq {seq} to {np.round(target_enu[:3], 2).tolist()} (ENU), "
            f"the reference there at t = {end_s:.2f} s"
        )
        self._publish(t_s, LiveState.MOVING, why=kind, seq=seq)

    # -- state --
    def _track(self, t_s: float, eta: np.ndarray) -> None:
        g = self._goal
        target = np.asarray(self.ref.target_eta_enu(), float)
        self._distance_m = round(float(np.linalg.norm(eta[:3] - target[:3])), 4)
        if g is not None:
            err = float(np.linalg.norm(eta[:3] - g["target"][:3]))
            if not self.ref.moving(t_s) and err <= self.s.tolerance_m:
                self.arrivals.append(
                    {
                        "seq": g["seq"],
                        "kind": g["kind"],
                        "t_command_s": round(g["t_command_s"], 3),
                        "t_reference_s": round(g["end_s"], 3),
                        "t_arrived_s": round(t_s, 3),
                        "error_m": round(err, 4),
                    }
                )
                self._settling = {
                    "arrival": self.arrivals[-1],
                    "target": g["target"],
                    "until_s": t_s + self.s.settle_s,
                    "errors": [],
                }
                self._goal = None
                self._publish(t_s, LiveState.ARRIVED, seq=g["seq"], error_m=round(err, 4))
        st = self._settling
        if st is not None:
            st["errors"].append(float(np.linalg.norm(eta[:3] - st["target"][:3])))
            if t_s >= st["until_s"]:
                self._settled()
        if t_s >= self._next_publish_s:
            self._publish(t_s, self.state)

    def _settled(self) -> None:
        """The hold error after the last arrival, over settle_s or until the next input came."""
        st, self._settling = self._settling, None
        if st is not None and st["errors"]:
            e = np.asarray(st["errors"])
            st["arrival"].update(
                hold_max_m=round(float(e.max()), 4),
                hold_rms_m=round(float(np.sqrt((e**2).mean())), 4),
                hold_periods=len(e),
            )

    def _publish(self, t_s: float, state: LiveState, **detail) -> None:
        self.state = state
        self._next_publish_s = t_s + 1.0 / self.s.state_rate_hz
        target = np.asarray(self.ref.target_eta_enu(), float)
        detail.setdefault("seq", self._seq)
        if self._distance_m is not None:
            detail.setdefault("distance_m", self._distance_m)
        for out in self.state_outputs:
            try:
                out.publish_state(state, t_s=round(t_s, 3), target_enu_m=np.round(target[:3], 3).tolist(), **detail)
            except Exception as exc:  # noqa: BLE001 - a state that cannot go out never stops the flight
                self.log(f"live: state not published on {type(out).__name__} ({exc})")
