"""The fleet bench's verdict on which resource ran out (pure functions: no processes started)."""

from __future__ import annotations

from offboard.commands.bench_fleet import limit_verdict, machine_shares


def _ticks(idle, steal, busy):
    return {"user": busy, "nice": 0, "system": 0, "idle": idle, "iowait": 0, "irq": 0, "softirq": 0, "steal": steal}


def test_machine_shares_are_percent_of_all_ticks_between_samples():
    shares = machine_shares(_ticks(100, 10, 1000), _ticks(110, 30, 1170))  # 200 ticks: 10 idle, 20 stolen
    assert shares == {"idle": 5.0, "steal": 10.0}
    assert machine_shares(None, _ticks(0, 0, 0)) is None


def test_verdict_names_cpu_when_no_idle_time_was_left_and_says_plants_starved():
    pairs = [
        {"telemetry_age_p99_ms": 900.0, "stop_reason": "link_lost"},
        {"telemetry_age_p99_ms": 70.0, "stop_reason": "completed"},
    ]
    text = limit_verdict({"pairs": pairs, "machine_pct": {"idle": 0.5, "steal": 8.0}})
    assert text.startswith("limit: CPU") and "plants starved" in text and "1 of 2 pairs did not complete" in text
    calm = limit_verdict({"pairs": pairs[1:], "machine_pct": {"idle": 40.0, "steal": 0.0}})
    assert calm.startswith("limit: not CPU") and "starved" not in calm


class _StallingClock:
    """Time moves when slept on; one wake-up comes `stall_s` late."""

    def __init__(self, stall_at: int, stall_s: float):
        self.t, self.sleeps, self.stall_at, self.stall_s = 0.0, 0, stall_at, stall_s

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.sleeps += 1
        self.t = max(self.t, t) + (self.stall_s if self.sleeps == self.stall_at else 0.0)


def test_the_bare_timer_counts_a_miss_by_the_loops_rule_and_reanchors():
    from offboard.commands.wake_probe import probe, summarize

    # a wake-up 20 ms late at 30 Hz is not a miss (the next period has not started); 40 ms is
    steady = len(probe(1.0, 30.0, _StallingClock(10, 0.0)))
    wakes = probe(1.0, 30.0, _StallingClock(10, 0.020))
    assert summarize(wakes)["misses"] == 0 and len(wakes) == steady
    wakes = probe(1.0, 30.0, _StallingClock(10, 0.040))
    res = summarize(wakes)
    assert res["misses"] == 1 and res["late_ms"]["max"] == 40.0
    assert len(wakes) < steady  # re-anchored: the late period's slot is not made up
    assert summarize(wakes, t_from=0.5)["misses"] == 0  # counted only inside the window


def test_verdict_sets_the_pairs_misses_beside_the_bare_timers():
    pairs = [{"telemetry_age_p99_ms": 5.0, "stop_reason": "completed", "deadline_miss_pct": p} for p in (0.2, 0.3, 2.0)]
    text = limit_verdict(
        {"pairs": pairs, "machine_pct": {"idle": 30.0, "steal": 1.0}, "host_baseline": {"miss_pct": 0.22}}
    )
    assert "median 0.30 % against the bare timer's 0.22 %" in text
