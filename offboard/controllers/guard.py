"""Limit-cycle guard: the controller must never keep oscillating against an autopilot.

A real autopilot's velocity loop (dead time, lag, acceleration limits) is dynamics the model
may not hold; estimators that chase it can close a loop that cycles well below 1 Hz with the
command slamming between its bounds. The guard watches the commands sent, per axis, and steps in:

Detect (LimitCycleGuard.update, pure: commands in, verdict out)
- oscillation: the fast part f = m - s of what the command does beyond the reference's own
  feed-forward (m = mu - mu_ff: an excitation flight's multisine swings mu by design and is no
  cycle; s: the moving average of m over `slow_tau_s`, into which the mission's own slow motion
  passes) swings across +-h (h = `swing_fraction` x mu_max) `min_swings` times in a row, each
  half-period within [min_half_period_s, max_half_period_s] (the band where limit cycles against
  an autopilot lie, down to an observer winding up slowly against a speed limit), as a cycle does:
  at a steady pace (the last half-periods within `regularity` of each other; the run is over once
  the next crossing is later than that, so a flag ends with the cycle) and not dying out (the last
  swing's peak at least `sustain_fraction` of the largest; the ringing after a disturbance step
  decays), while the tracking error on that axis stays above `error_floor` (RMS over
  `error_window_s`): a command that swings to reject the paper's disturbance steps keeps the error
  small and is the controller working, not cycling;
- bang-bang saturation: at least `saturation_fraction` of the last `saturation_window_s` at
  +mu_max AND as much at -mu_max (one-sided saturation is the controller closing a large gap,
  e.g. the paper's start 5 m below the reference, and is left alone);
- bound-to-bound swings: the oscillation test across the wide band +-`wide_swing_fraction` x
  mu_max. This and the bang-bang test count from `saturation_start_after_s` (the first second in
  flight), the narrow oscillation test only from `start_after_s`.
Respond in stages (each reported once, never undone within the flight):
  1. DROP_ESTIMATES: the observer and the adaptive law are taken out, the NMPC predicts with
     d = 0 (nominal: what the model alone can do is never worse than the estimates cycling);
  2. REDUCE_GAIN: if still cycling `escalate_after_s` later, what the command of each cycling axis
     adds beyond the reference's feed-forward is scaled by k (a pure loop-gain reduction, no added
     lag), k halved each further `escalate_after_s` down to `min_gain`. The feed-forward passes
     whole: scaling it too would make the vehicle lag the moving reference. (A blend toward the
     command's moving average would add lag, turning a saturated start into a slow swing.)

GuardedStack wraps a ControlStack and keeps the stack's contract (controllers/contract.py), so
the flight loop needs no change: the guard is applied to every command.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np

from offboard.controllers.contract import StackWrapper
from offboard.controllers.stack import ControlStack, ControlStep
from offboard.estimators import AdaptiveLaw
from offboard.frames import wrap_pi

AXES = ("x", "y", "z", "yaw")


class GuardLevel(enum.IntEnum):
    NORMAL = 0
    DROP_ESTIMATES = 1
    REDUCE_GAIN = 2


@dataclass(frozen=True)
class GuardSettings:
    slow_tau_s: float = 1.0  # the command's slow part: first-order average, time constant
    swing_fraction: float = 0.15  # hysteresis h as a fraction of mu_max
    min_swings: int = 4  # alternate crossings of +-h in a row (two full cycles)
    min_half_period_s: float = 0.3
    max_half_period_s: float = 6.0  # the mission's own motion is slower still
    regularity: float = 2.0  # longest / shortest of the last min_swings - 1 half-periods
    sustain_fraction: float = 0.6  # the last half-swing's peak |f| against the largest of them
    saturation_window_s: float = 4.0
    saturation_fraction: float = 0.15  # of the window at each bound
    escalate_after_s: float = 8.0  # still cycling this long after a response: the next stage (the
    # nominal NMPC needs a few seconds to settle once estimates are out)
    min_gain: float = 0.5
    start_after_s: float = 0.0  # scenario time before which no oscillation is flagged (the catch-up
    # of a start away from the reference swings the command by design)
    saturation_start_after_s: float = 0.0  # ... and no bang-bang: the catch-up saturates one side only, so
    # from bound to bound is a cycle from the first second
    wide_swing_fraction: float = 0.7  # swings across +-this x mu_max (bound to nearly the other bound)
    # count from saturation_start_after_s too
    error_window_s: float = 4.0  # a swing counts as a limit cycle only if it costs tracking:
    error_floor: tuple = (0.3, 0.3, 0.3, 0.2)  # RMS error over the window at least this (m, m, m, rad)


def tracking_error(target_eta, eta) -> tuple[float, float, float, float]:
    """The error each command axis answers for, as `LimitCycleGuard.update` takes it: the horizontal
    distance for x and y, then z, then the yaw error wrapped to (-pi, pi]."""
    ex, ey, ez, epsi = (float(r) - float(v) for r, v in zip(target_eta, eta))
    horizontal = math.hypot(ex, ey)
    return horizontal, horizontal, ez, wrap_pi(epsi)


@dataclass(frozen=True)
class GuardVerdict:
    level: GuardLevel
    gain: float  # smallest k applied to an axis' command (1: untouched)
    cycling: tuple[bool, ...]  # per axis, now
    message: str | None = None  # set on the step a response starts


@dataclass
class _Axis:
    sign: int = 0  # last side of the band crossed (+1, -1, 0 none yet)
    last_cross_s: float | None = None
    swings: int = 0
    half_periods: list = field(default_factory=list)  # of the current run of swings, s
    peaks: list = field(default_factory=list)  # largest |f| of each finished half-swing
    peak: float = 0.0  # ... of the half-swing under way


class LimitCycleGuard:
    """Pure: update(t, mu) once per control period with the command about to be sent."""

    def __init__(self, dt: float, mu_max, settings: GuardSettings = GuardSettings(), can_drop_estimates=True):
        self.dt = float(dt)
        self.mu_max = np.asarray(mu_max, float)
        self.s = settings
        self.can_drop_estimates = can_drop_estimates
        self.reset()

    def reset(self) -> None:
        self._slow = None
        self._axes = [_Axis() for _ in AXES]
        self._wide_axes = [_Axis() for _ in AXES]  # the same swings counted across the wide band
        # Per period this runs on plain floats, four axes: numpy's per-call cost on 4-vectors would
        # dominate it. The windows are ring buffers with running sums: at a bound (+ and - side, per
        # axis), and the squared error.
        self._mu_max = [float(m) for m in self.mu_max]
        self._sat_ring = [None] * max(1, int(round(self.s.saturation_window_s / self.dt)))
        self._sat_count = [0] * (2 * len(AXES))  # +side per axis, then -side per axis
        self._sat_seen = 0
        self._err_ring = [None] * max(1, int(round(self.s.error_window_s / self.dt)))
        self._err_sum = [0.0] * len(AXES)  # of the squares in the window
        self._err_seen = 0
        self._error_floor = [float(f) for f in self.s.error_floor]
        self.level = GuardLevel.NORMAL
        self.gain = 1.0
        self.axis_gain = np.ones(len(AXES))
        self._responded_s = None
        self.events: list[str] = []
        self.cycling_s = np.zeros(len(AXES))  # time each axis was flagged
        self._cycling_since = None
        self.longest_cycle_s = 0.0

    def slow_part(self) -> np.ndarray:
        return np.array(self._slow) if self._slow is not None else np.zeros(len(AXES))

    def _oscillating(self, t: float, fast: list, band_fraction: float, axes: list[_Axis]) -> list:
        s = self.s
        out = [False] * len(AXES)
        n = s.min_swings - 1  # half-periods between min_swings crossings
        for i, ax in enumerate(axes):
            h = band_fraction * self._mu_max[i]
            f = fast[i]
            side = 1 if f > h else (-1 if f < -h else 0)
            ax.peak = max(ax.peak, abs(f))
            if side and side != ax.sign:
                half = t - ax.last_cross_s if ax.last_cross_s is not None and ax.sign else None
                if half is not None and s.min_half_period_s <= half <= s.max_half_period_s:
                    ax.swings += 1
                    ax.half_periods = (ax.half_periods + [half])[-n:]
                    ax.peaks = (ax.peaks + [ax.peak])[-n:]
                else:
                    ax.swings, ax.half_periods, ax.peaks = 1, [], []
                ax.sign, ax.last_cross_s, ax.peak = side, t, abs(f)
            if ax.last_cross_s is not None and t - ax.last_cross_s > self._overdue_s(ax):
                ax.swings = 0  # it stopped swinging
            out[i] = (
                ax.swings >= s.min_swings
                and max(ax.half_periods) <= s.regularity * min(ax.half_periods)
                and ax.peaks[-1] >= s.sustain_fraction * max(ax.peaks)
            )
        return out

    def _overdue_s(self, ax: _Axis) -> float:
        """How long after its last crossing a run of swings is over. A cycle keeps its pace: once the
        next crossing is later than `regularity` x the longest recent half-period, the regularity test
        would fail on it anyway, so the cycle has ended now, not when that crossing (or
        max_half_period_s) comes: waiting for max_half_period_s would keep a cycle flagged long after
        the command has settled."""
        if not ax.half_periods:
            return self.s.max_half_period_s
        return min(self.s.max_half_period_s, self.s.regularity * max(ax.half_periods))

    def _forget_swings(self, axes: list[_Axis]) -> None:
        for ax in axes:
            ax.swings, ax.half_periods, ax.peaks = 0, [], []

    def _costly(self, error) -> list:
        """Per axis: the RMS of the error over the last error_window_s is at least its floor."""
        ring, sums = self._err_ring, self._err_sum
        k = self._err_seen % len(ring)
        squares = [float(e) * float(e) for e in error]
        leaving = ring[k]
        ring[k] = squares
        self._err_seen += 1
        finite = all(map(math.isfinite, squares)) and (leaving is None or all(map(math.isfinite, leaving)))
        if k == len(ring) - 1 or not finite:  # exact sums again: once per window (no drift of the +- updates),
            filled = [row for row in ring if row is not None]  # and where a NaN enters or leaves the window
            sums[:] = [math.fsum(row[i] for row in filled) for i in range(len(AXES))]
        else:
            for i, sq in enumerate(squares):
                sums[i] += sq - (leaving[i] if leaving else 0.0)
        n = min(self._err_seen, len(ring))
        floor = self._error_floor
        return [max(sums[i], 0.0) >= floor[i] * floor[i] * n for i in range(len(AXES))]

    def _bang_bang(self, mu: list) -> list:
        """Per axis: at least saturation_fraction of the last saturation_window_s at each bound."""
        ring, count = self._sat_ring, self._sat_count
        k = self._sat_seen % len(ring)
        row = [m >= top * (1 - 1e-6) for m, top in zip(mu, self._mu_max)] + [
            m <= -top * (1 - 1e-6) for m, top in zip(mu, self._mu_max)
        ]
        leaving = ring[k]
        if leaving:
            for i, was in enumerate(leaving):
                count[i] -= was
        for i, now in enumerate(row):
            count[i] += now
        ring[k] = row
        self._sat_seen += 1
        if self._sat_seen < len(ring):
            return [False] * len(AXES)
        need = self.s.saturation_fraction * len(ring)
        m = len(AXES)
        return [count[i] >= need and count[m + i] >= need for i in range(m)]

    def update(self, t: float, mu, error=None, expected=None) -> GuardVerdict:
        """error: per command axis, the tracking error it answers for (x and y: the horizontal
        distance, z, yaw), or None to judge the command alone. expected: the command the
        reference itself asks for (the model's feed-forward), or None: only what the command does
        beyond it can be a limit cycle (an excitation flight's multisine swings the command fast
        by design). Saturation is judged on mu itself."""
        mu = [float(m) for m in mu]
        own = mu if expected is None else [m - float(e) for m, e in zip(mu, expected)]
        a = self.dt / (self.s.slow_tau_s + self.dt)
        slow = self._slow = own if self._slow is None else [s + a * (o - s) for s, o in zip(self._slow, own)]
        fast = [o - s for o, s in zip(own, slow)]
        if t < self.s.start_after_s:  # the catch-up's swings are not evidence of a cycle later
            self._forget_swings(self._axes)
        if t < self.s.saturation_start_after_s:
            self._forget_swings(self._wide_axes)
        osc = self._oscillating(t, fast, self.s.swing_fraction, self._axes)
        wide = self._oscillating(t, fast, self.s.wide_swing_fraction, self._wide_axes)
        if error is not None:
            costly = self._costly(error)
            osc = [o and c for o, c in zip(osc, costly)]
            wide = [w and c for w, c in zip(wide, costly)]
        sat = self._bang_bang(mu)
        # from bound to bound (or nearly) is watched from saturation_start_after_s: no catch-up does that
        narrow_on, wide_on = t >= self.s.start_after_s, t >= self.s.saturation_start_after_s
        osc = [(o and narrow_on) or (w and wide_on) for o, w in zip(osc, wide)]
        sat = [b and wide_on for b in sat]
        cycling = tuple(o or b for o, b in zip(osc, sat))
        message = None
        if any(cycling):
            self.cycling_s += np.array(cycling) * self.dt
            self._cycling_since = t if self._cycling_since is None else self._cycling_since
            self.longest_cycle_s = max(self.longest_cycle_s, t - self._cycling_since + self.dt)
            message = self._respond(t, np.array(cycling), np.array(osc), np.array(sat))
        else:
            self._cycling_since = None
        return GuardVerdict(self.level, self.gain, cycling, message)

    def _respond(self, t, cycling, osc, sat) -> str | None:
        s = self.s
        if self._responded_s is not None and t - self._responded_s < s.escalate_after_s:
            return None
        what = ", ".join(
            f"{AXES[i]} ({'oscillating' if osc[i] else ''}{' and ' if osc[i] and sat[i] else ''}"
            f"{'at its bound' if sat[i] else ''})"
            for i in np.flatnonzero(cycling)
        )
        if self.level is GuardLevel.NORMAL and self.can_drop_estimates:
            self.level = GuardLevel.DROP_ESTIMATES
            action = "estimates dropped from the prediction (nominal NMPC from now on)"
        elif np.any(self.axis_gain[cycling] > s.min_gain):
            self.level = GuardLevel.REDUCE_GAIN
            self.axis_gain[cycling] = np.maximum(s.min_gain, self.axis_gain[cycling] / 2)
            self.gain = float(self.axis_gain.min())
            action = "command scaled by " + ", ".join(
                f"{self.axis_gain[i]:g} on {AXES[i]}" for i in np.flatnonzero(cycling)
            )
        else:
            return None
        self._responded_s = t
        message = f"guard at t = {t:.1f} s: limit cycle on {what}: {action}"
        self.events.append(message)
        return message

    def shape(self, mu, expected=None) -> np.ndarray:
        """The command with each axis' gain applied to what it adds beyond `expected` (the
        feed-forward given to update; None: to the whole command)."""
        mu = np.asarray(mu, float)
        base = np.zeros_like(mu) if expected is None else np.asarray(expected, float)
        return base + (mu - base) * self.axis_gain

    def report(self) -> dict:
        return {
            "level": self.level.name.lower(),
            "gain": [float(g) for g in self.axis_gain],
            "events": list(self.events),
            "cycling_s": {a: round(float(v), 2) for a, v in zip(AXES, self.cycling_s)},
            "longest_cycle_s": round(self.longest_cycle_s, 2),
        }


# In flight: the first 12 s of a scenario are left to the controller's swings (the paper's start is 5 m
# below and 3 m behind the reference; closing that gap under the disturbance steps swings the command),
# not its bang-bang: that is watched from the start (saturation_start_after_s = 0).
FLIGHT_SETTINGS = GuardSettings(start_after_s=12.0)
# The approach to the start (controllers/approach.py): only from bound to bound, from its first second.
BANG_BANG_ONLY = GuardSettings(start_after_s=float("inf"))


class GuardedStack(StackWrapper):
    """A ControlStack with a LimitCycleGuard on its output (the same contract for the loop)."""

    def __init__(self, stack: ControlStack, guard: LimitCycleGuard | None = None, log=None):
        super().__init__(stack)
        self.inner: ControlStack = stack
        uses_estimates = stack.observer is not None or stack.adaptive is not None
        self.guard = guard or LimitCycleGuard(
            stack.dt, stack.config.mu_max, FLIGHT_SETTINGS, can_drop_estimates=uses_estimates
        )
        self._log = log or (lambda text: None)
        self._mu_max = np.asarray(stack.config.mu_max, float)

    @property
    def adaptive(self) -> AdaptiveLaw | None:
        return self.inner.adaptive

    def reset(self) -> None:
        self.inner.reset()
        self.guard.reset()

    def drop_estimates(self) -> None:
        """Observer and adaptive law out: the stack then runs as its nominal NMPC."""
        self.inner.observer = None
        self.inner.adaptive = None

    def step(self, t: float, eta, nu, state_age_s: float = 0.0) -> ControlStep:
        out = self.inner.step(t, eta, nu, state_age_s)
        # judged: what the controller asks beyond the reference (NMPC plus adaptive part, before the rate
        # limit: that limit only shapes it, and lags a fast excitation's command behind its feed-forward);
        # the reference's own feed-forward for this command, kept by the step just taken (no second
        # sampling of the reference, which is costly for a multisine)
        shaping = (float(m) - float(n) - float(a) for m, n, a in zip(out.mu, out.mu_nmpc, out.mu_adaptive))
        own_base = [float(ff) + (d if math.isfinite(d) else 0.0) for ff, d in zip(self.inner.reference_ff, shaping)]
        verdict = self.guard.update(t, out.mu, tracking_error(out.eta_ref, eta), own_base)
        if verdict.message:
            self._log(verdict.message)
            if verdict.level is GuardLevel.DROP_ESTIMATES:
                self.drop_estimates()
        if verdict.gain < 1.0:
            mu = np.clip(self.guard.shape(out.mu, own_base), -self._mu_max, self._mu_max)
            self.inner.notify_sent(mu)
            out = replace(out, mu=mu)
        return out

    def report(self) -> dict:
        return self.guard.report()
